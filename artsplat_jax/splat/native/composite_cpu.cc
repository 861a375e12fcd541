// Native CPU backend of the tiled compositor (XLA FFI custom calls).
//
// Same inputs, outputs and per-pixel semantics as the XLA "lockstep" compositor in
// composite.py (gsplat "classic"), but with a dynamic loop per tile: each tile walks only its
// own list, each entry only visits the pixels of its alpha >= 1/255 box inside the tile, and a
// tile stops as soon as all 256 pixels have terminated. Tiles are split over threads; the
// backward pass accumulates per-thread instance gradients, summed at the end (deterministic).
//
// Layouts (row-major):
//   feats  [6 + F, I + 1]  rows mx, my, a, b, c, o, f_1..f_F; last column = zero sentinel
//   table  [kmax, nt]      instance ids per tile, front to back; counts [nt]
//   ox, oy [nt]            tile origins in pixels
//   acc    [F, nt, 256], trans [nt, 256], last [nt, 256] (int32, -1 = nothing blended)

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <thread>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

constexpr int kTile = 16;
constexpr int kPix = kTile * kTile;
constexpr int kGeom = 6;

template <typename T>
struct Consts {
  static constexpr T kAlphaMin = T(1.0) / T(255.0);
  static constexpr T kTransMin = T(1e-4);
};

int NumThreads(int64_t work_items) {
  int hw = static_cast<int>(std::thread::hardware_concurrency());
  hw = std::max(1, std::min(hw, 8));
  return static_cast<int>(std::max<int64_t>(1, std::min<int64_t>(hw, work_items)));
}

template <typename Fn>
void ParallelFor(int64_t n, int threads, Fn fn) {
  if (threads <= 1) { fn(0, 0, n); return; }
  std::vector<std::thread> pool;
  const int64_t per = (n + threads - 1) / threads;
  for (int t = 0; t < threads; ++t) {
    const int64_t lo = t * per, hi = std::min(n, lo + per);
    if (lo >= hi) break;
    pool.emplace_back([=] { fn(t, lo, hi); });
  }
  for (auto& th : pool) th.join();
}

// exp(x) for x <= 0 written without branches or libm calls so that the 16-lane pixel loops
// vectorise (Cephes expf: range reduction by ln 2 and a degree-6 polynomial, ~1 ulp).
inline float ExpNeg(float x) {
  x = std::max(x, -87.0f);
  const float n = std::floor(x * 1.44269504088896341f + 0.5f);
  const float r = x - n * 0.693359375f + n * 2.12194440e-4f;
  float p = 1.9875691500e-4f;
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  const float y = p * r * r + r + 1.0f;
  const int32_t bits = (static_cast<int32_t>(n) + 127) << 23;
  float scale;
  std::memcpy(&scale, &bits, sizeof(scale));
  return y * scale;
}
inline double ExpNeg(double x) { return std::exp(x); }

constexpr int kNF = 4;  // composited features: RGB + depth (what render() passes)

// Rows [y0, y1) of the tile that can hold alpha >= 1/255 for this entry; whole 16-pixel rows
// are evaluated (fixed trip count -> one vector per row), pixels outside the ellipse simply
// fail the alpha test exactly as in the XLA compositor.
template <typename T>
inline bool RowRange(T my, T a, T b, T c, T o, T oy, int* y0, int* y1) {
  if (!(o >= Consts<T>::kAlphaMin)) return false;
  const T det = a * c - b * b;
  if (!(det > T(0))) { *y0 = 0; *y1 = kTile; return true; }
  const T l2 = T(2) * std::log(o / Consts<T>::kAlphaMin) * T(1.0001) + T(1e-4);
  const T ey = std::sqrt(l2 * a / det) + T(1);
  const T fy0 = std::floor(my - ey - oy - T(0.5)), fy1 = std::ceil(my + ey - oy - T(0.5)) + T(1);
  *y0 = static_cast<int>(std::max(T(0), std::min(T(kTile), fy0)));
  *y1 = static_cast<int>(std::max(T(0), std::min(T(kTile), fy1)));
  return *y0 < *y1;
}

template <typename T, ffi::DataType DT>
ffi::Error Forward(ffi::Buffer<DT> feats, ffi::Buffer<ffi::S32> table,
                   ffi::Buffer<ffi::S32> counts, ffi::Buffer<DT> oxs, ffi::Buffer<DT> oys,
                   ffi::ResultBuffer<DT> acc, ffi::ResultBuffer<DT> trans,
                   ffi::ResultBuffer<ffi::S32> last, T max_alpha) {
  const auto fd = feats.dimensions();
  const int64_t nrow = fd[0], ninst = fd[1];
  if (nrow != kGeom + kNF) return ffi::Error::InvalidArgument("feats must have 10 rows");
  const int64_t kmax = table.dimensions()[0], nt = table.dimensions()[1];
  const T* fe = feats.typed_data();
  const int32_t* tab = table.typed_data();
  const int32_t* cnt = counts.typed_data();
  const T* ox = oxs.typed_data();
  const T* oy = oys.typed_data();
  T* out_acc = acc->typed_data();
  T* out_t = trans->typed_data();
  int32_t* out_last = last->typed_data();

  ParallelFor(nt, NumThreads(nt), [&](int, int64_t lo, int64_t hi) {
    alignas(64) T tr[kPix];
    alignas(64) T ac[kNF][kPix];
    alignas(64) T done[kPix];
    alignas(64) int32_t ls[kPix];
    alignas(64) T w16[kTile];
    int row_done[kTile];
    for (int64_t t = lo; t < hi; ++t) {
      std::fill(row_done, row_done + kTile, 0);
      std::fill(tr, tr + kPix, T(1));
      std::fill(&ac[0][0], &ac[0][0] + kNF * kPix, T(0));
      std::fill(done, done + kPix, T(0));
      std::fill(ls, ls + kPix, -1);
      int n_done = 0;
      const int64_t n = std::min<int64_t>(cnt[t], kmax);
      for (int64_t k = 0; k < n && n_done < kPix; ++k) {
        const int64_t g = tab[k * nt + t];
        if (g < 0 || g >= ninst) continue;
        const T mx = fe[0 * ninst + g], my = fe[1 * ninst + g], a = fe[2 * ninst + g],
                b = fe[3 * ninst + g], c = fe[4 * ninst + g], o = fe[5 * ninst + g];
        int y0, y1;
        if (!RowRange<T>(my, a, b, c, o, oy[t], &y0, &y1)) continue;
        T f[kNF];
        for (int q = 0; q < kNF; ++q) f[q] = fe[(kGeom + q) * ninst + g];
        const T mxo = mx - ox[t], myo = my - oy[t];
        const int32_t k32 = static_cast<int32_t>(k);
        for (int py = y0; py < y1; ++py) {
          if (row_done[py] == kTile) continue;  // every pixel of this row has terminated
          const T dy = myo - (T(py) + T(0.5));
          T* __restrict trp = tr + py * kTile;
          T* __restrict dn = done + py * kTile;
          int32_t* __restrict lp = ls + py * kTile;
          int stops = 0;
          for (int px = 0; px < kTile; ++px) {
            const T dx = mxo - (T(px) + T(0.5));
            const T sigma = T(0.5) * (a * dx * dx + c * dy * dy) + b * dx * dy;
            const T alpha = std::min(max_alpha, o * ExpNeg(-std::max(sigma, T(0))));
            const bool ok = (sigma >= T(0)) & (alpha >= Consts<T>::kAlphaMin) & (dn[px] == T(0));
            const T t_next = trp[px] * (T(1) - alpha);
            const bool stop = ok & (t_next <= Consts<T>::kTransMin);
            const bool blend = ok & !stop;
            w16[px] = blend ? alpha * trp[px] : T(0);
            trp[px] = blend ? t_next : trp[px];
            dn[px] = stop ? T(1) : dn[px];
            lp[px] = blend ? k32 : lp[px];
            stops += stop ? 1 : 0;
          }
          for (int q = 0; q < kNF; ++q) {
            T* __restrict acp = ac[q] + py * kTile;
            for (int px = 0; px < kTile; ++px) acp[px] += w16[px] * f[q];
          }
          n_done += stops;
          row_done[py] += stops;
        }
      }
      std::copy(tr, tr + kPix, out_t + t * kPix);
      std::copy(ls, ls + kPix, out_last + t * kPix);
      for (int q = 0; q < kNF; ++q) std::copy(ac[q], ac[q] + kPix, out_acc + (q * nt + t) * kPix);
    }
  });
  return ffi::Error::Success();
}

template <typename T, ffi::DataType DT>
ffi::Error Backward(ffi::Buffer<DT> feats, ffi::Buffer<ffi::S32> table,
                    ffi::Buffer<ffi::S32> counts, ffi::Buffer<DT> oxs, ffi::Buffer<DT> oys,
                    ffi::Buffer<DT> trans_final, ffi::Buffer<ffi::S32> last,
                    ffi::Buffer<DT> g_acc, ffi::Buffer<DT> g_trans,
                    ffi::ResultBuffer<DT> d_feats, T max_alpha) {
  const auto fd = feats.dimensions();
  const int64_t nrow = fd[0], ninst = fd[1];
  if (nrow != kGeom + kNF) return ffi::Error::InvalidArgument("feats must have 10 rows");
  const int64_t kmax = table.dimensions()[0], nt = table.dimensions()[1];
  const T* fe = feats.typed_data();
  const int32_t* tab = table.typed_data();
  const int32_t* cnt = counts.typed_data();
  const T* ox = oxs.typed_data();
  const T* oy = oys.typed_data();
  const T* tf = trans_final.typed_data();
  const int32_t* lst = last.typed_data();
  const T* ga = g_acc.typed_data();
  const T* gt = g_trans.typed_data();
  T* out = d_feats->typed_data();

  const int threads = NumThreads(nt);
  std::vector<std::vector<T>> partial(threads);
  ParallelFor(nt, threads, [&](int tid, int64_t lo, int64_t hi) {
    std::vector<T>& grad = partial[tid];
    grad.assign(nrow * ninst, T(0));
    alignas(64) T tcur[kPix];
    alignas(64) T behind[kNF][kPix];
    alignas(64) T gac[kNF][kPix];
    alignas(64) T tterm[kPix];
    alignas(64) T dl[kGeom + kNF][kTile];
    for (int64_t t = lo; t < hi; ++t) {
      const int32_t* ls_t = lst + t * kPix;
      int32_t max_last = -1;
      int32_t row_last[kTile];
      for (int py = 0; py < kTile; ++py) {
        row_last[py] = -1;
        for (int px = 0; px < kTile; ++px)
          row_last[py] = std::max(row_last[py], ls_t[py * kTile + px]);
        max_last = std::max(max_last, row_last[py]);
      }
      for (int p = 0; p < kPix; ++p) {
        tcur[p] = tf[t * kPix + p];
        tterm[p] = gt[t * kPix + p] * tf[t * kPix + p];   // dL/dT_final * T_final
      }
      for (int q = 0; q < kNF; ++q)
        for (int p = 0; p < kPix; ++p) gac[q][p] = ga[(q * nt + t) * kPix + p];
      std::fill(&behind[0][0], &behind[0][0] + kNF * kPix, T(0));
      const int64_t n = std::min<int64_t>(std::min<int64_t>(cnt[t], kmax), max_last + 1);
      for (int64_t k = n - 1; k >= 0; --k) {
        const int64_t g = tab[k * nt + t];
        if (g < 0 || g >= ninst) continue;
        const T mx = fe[0 * ninst + g], my = fe[1 * ninst + g], a = fe[2 * ninst + g],
                b = fe[3 * ninst + g], c = fe[4 * ninst + g], o = fe[5 * ninst + g];
        int y0, y1;
        if (!RowRange<T>(my, a, b, c, o, oy[t], &y0, &y1)) continue;
        T f[kNF];
        for (int q = 0; q < kNF; ++q) f[q] = fe[(kGeom + q) * ninst + g];
        const T mxo = mx - ox[t], myo = my - oy[t];
        const int32_t k32 = static_cast<int32_t>(k);
        std::fill(&dl[0][0], &dl[0][0] + (kGeom + kNF) * kTile, T(0));
        for (int py = y0; py < y1; ++py) {
          if (k32 > row_last[py]) continue;  // entry lies behind every pixel's last blend
          const T dy = myo - (T(py) + T(0.5));
          const int base = py * kTile;
          for (int px = 0; px < kTile; ++px) {
            const int p = base + px;
            const T dx = mxo - (T(px) + T(0.5));
            const T sigma = T(0.5) * (a * dx * dx + c * dy * dy) + b * dx * dy;
            const T gauss = ExpNeg(-std::max(sigma, T(0)));
            const T raw = o * gauss;
            const T alpha = std::min(max_alpha, raw);
            const bool active = (sigma >= T(0)) & (alpha >= Consts<T>::kAlphaMin) & (k32 <= ls_t[p]);
            const T ra = T(1) / (T(1) - alpha);
            const T t_i = tcur[p] * ra;
            const T w = active ? alpha * t_i : T(0);
            T d_alpha = -tterm[p] * ra;
            for (int q = 0; q < kNF; ++q) {
              d_alpha += gac[q][p] * (f[q] * t_i - behind[q][p] * ra);
              dl[kGeom + q][px] += w * gac[q][p];
              behind[q][p] += w * f[q];
            }
            tcur[p] = active ? t_i : tcur[p];
            const T da = (active & (raw <= max_alpha)) ? d_alpha : T(0);
            const T ds = -o * gauss * da;
            dl[0][px] += ds * (a * dx + b * dy);
            dl[1][px] += ds * (b * dx + c * dy);
            dl[2][px] += ds * T(0.5) * dx * dx;
            dl[3][px] += ds * dx * dy;
            dl[4][px] += ds * T(0.5) * dy * dy;
            dl[5][px] += gauss * da;
          }
        }
        for (int r = 0; r < kGeom + kNF; ++r) {
          T sum = T(0);
          for (int px = 0; px < kTile; ++px) sum += dl[r][px];
          grad[r * ninst + g] += sum;
        }
      }
    }
  });
  std::fill(out, out + nrow * ninst, T(0));
  for (const auto& grad : partial)
    if (!grad.empty())
      for (int64_t i = 0; i < nrow * ninst; ++i) out[i] += grad[i];
  return ffi::Error::Success();
}

// Binning without a pair buffer: exact per-tile counts, then a counting-sort placement of the
// instances in (depth, index) order straight into the [kmax, nt] table. Same lists as the XLA
// path's stable sort on (tile, depth) of index-ordered pairs.
template <typename T, ffi::DataType DT>
ffi::Error Bin(ffi::Buffer<ffi::S32> rects, ffi::Buffer<DT> depths,
               ffi::ResultBuffer<ffi::S32> table, ffi::ResultBuffer<ffi::S32> counts,
               int64_t n_per_cam, int64_t grid_w, int64_t tiles_per_cam) {
  const int64_t ninst = depths.dimensions()[0];
  const int64_t kmax = table->dimensions()[0], nt = table->dimensions()[1];
  const int32_t* r = rects.typed_data();
  const T* dep = depths.typed_data();
  int32_t* tab = table->typed_data();
  int32_t* cnt = counts->typed_data();
  std::fill(cnt, cnt + nt, 0);
  std::fill(tab, tab + kmax * nt, static_cast<int32_t>(ninst));  // sentinel
  std::vector<int32_t> order;
  order.reserve(ninst);
  for (int64_t i = 0; i < ninst; ++i) {
    const int32_t x0 = r[4 * i], x1 = r[4 * i + 1], y0 = r[4 * i + 2], y1 = r[4 * i + 3];
    if (x1 <= x0 || y1 <= y0) continue;
    order.push_back(static_cast<int32_t>(i));
    const int64_t base = (n_per_cam > 0 ? i / n_per_cam : 0) * tiles_per_cam;
    for (int32_t ty = y0; ty < y1; ++ty)
      for (int32_t tx = x0; tx < x1; ++tx) ++cnt[base + ty * grid_w + tx];
  }
  std::stable_sort(order.begin(), order.end(),
                   [dep](int32_t u, int32_t v) { return dep[u] < dep[v]; });
  std::vector<int32_t> cursor(nt, 0);
  for (const int32_t i : order) {
    const int32_t x0 = r[4 * i], x1 = r[4 * i + 1], y0 = r[4 * i + 2], y1 = r[4 * i + 3];
    const int64_t base = (n_per_cam > 0 ? i / n_per_cam : 0) * tiles_per_cam;
    for (int32_t ty = y0; ty < y1; ++ty)
      for (int32_t tx = x0; tx < x1; ++tx) {
        const int64_t t = base + ty * grid_w + tx;
        if (cursor[t] < kmax) tab[cursor[t] * nt + t] = i;
        ++cursor[t];
      }
  }
  return ffi::Error::Success();
}

}  // namespace

#define ARTSPLAT_BIND_BIN(DT)                                                            \
  ffi::Ffi::Bind()                                                                       \
      .Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<DT>>()                               \
      .Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>()                         \
      .Attr<int64_t>("n_per_cam").Attr<int64_t>("grid_w").Attr<int64_t>("tiles_per_cam")

XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatBinF32, (Bin<float, ffi::F32>), ARTSPLAT_BIND_BIN(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatBinF64, (Bin<double, ffi::F64>), ARTSPLAT_BIND_BIN(ffi::F64));

#define ARTSPLAT_BIND_FWD(DT)                                                            \
  ffi::Ffi::Bind()                                                                       \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::S32>>()  \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                                     \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<ffi::S32>>()

#define ARTSPLAT_BIND_BWD(DT)                                                            \
  ffi::Ffi::Bind()                                                                       \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::S32>>()  \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()              \
      .Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()        \
      .Ret<ffi::Buffer<DT>>()

XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatCompositeFwdF32, (Forward<float, ffi::F32>),
                              ARTSPLAT_BIND_FWD(ffi::F32).Attr<float>("max_alpha"));
XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatCompositeFwdF64, (Forward<double, ffi::F64>),
                              ARTSPLAT_BIND_FWD(ffi::F64).Attr<double>("max_alpha"));
XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatCompositeBwdF32, (Backward<float, ffi::F32>),
                              ARTSPLAT_BIND_BWD(ffi::F32).Attr<float>("max_alpha"));
XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatCompositeBwdF64, (Backward<double, ffi::F64>),
                              ARTSPLAT_BIND_BWD(ffi::F64).Attr<double>("max_alpha"));
