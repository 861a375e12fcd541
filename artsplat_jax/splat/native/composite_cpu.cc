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

// Conservative pixel box [x0, x1) x [y0, y1) (tile-local) where o exp(-sigma) >= 1/255 can hold.
template <typename T>
inline bool PixelBox(T mx, T my, T a, T b, T c, T o, T ox, T oy, int* x0, int* x1, int* y0,
                     int* y1) {
  if (!(o >= Consts<T>::kAlphaMin)) return false;
  const T det = a * c - b * b;
  if (!(det > T(0))) {
    *x0 = 0; *x1 = kTile; *y0 = 0; *y1 = kTile;  // not PSD: let the per-pixel test decide
    return true;
  }
  const T l2 = T(2) * std::log(o / Consts<T>::kAlphaMin) * T(1.0001) + T(1e-4);
  const T ex = std::sqrt(l2 * c / det) + T(1);   // sqrt(2 L Sigma_xx) + 1 px margin
  const T ey = std::sqrt(l2 * a / det) + T(1);
  // Pixel j has centre ox + j + 0.5.
  const T fx0 = std::floor(mx - ex - ox - T(0.5)), fx1 = std::ceil(mx + ex - ox - T(0.5)) + T(1);
  const T fy0 = std::floor(my - ey - oy - T(0.5)), fy1 = std::ceil(my + ey - oy - T(0.5)) + T(1);
  *x0 = static_cast<int>(std::max(T(0), std::min(T(kTile), fx0)));
  *x1 = static_cast<int>(std::max(T(0), std::min(T(kTile), fx1)));
  *y0 = static_cast<int>(std::max(T(0), std::min(T(kTile), fy0)));
  *y1 = static_cast<int>(std::max(T(0), std::min(T(kTile), fy1)));
  return *x0 < *x1 && *y0 < *y1;
}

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

template <typename T, ffi::DataType DT>
ffi::Error Forward(ffi::Buffer<DT> feats, ffi::Buffer<ffi::S32> table,
                   ffi::Buffer<ffi::S32> counts, ffi::Buffer<DT> oxs, ffi::Buffer<DT> oys,
                   ffi::ResultBuffer<DT> acc, ffi::ResultBuffer<DT> trans,
                   ffi::ResultBuffer<ffi::S32> last, T max_alpha) {
  const auto fd = feats.dimensions();
  const int64_t nrow = fd[0], ninst = fd[1], nf = nrow - kGeom;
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
    std::vector<T> tr(kPix), ac(nf * kPix);
    std::vector<int32_t> ls(kPix);
    std::vector<uint8_t> done(kPix);
    for (int64_t t = lo; t < hi; ++t) {
      std::fill(tr.begin(), tr.end(), T(1));
      std::fill(ac.begin(), ac.end(), T(0));
      std::fill(ls.begin(), ls.end(), -1);
      std::fill(done.begin(), done.end(), 0);
      int n_done = 0;
      const int64_t n = std::min<int64_t>(cnt[t], kmax);
      for (int64_t k = 0; k < n && n_done < kPix; ++k) {
        const int64_t g = tab[k * nt + t];
        if (g < 0 || g >= ninst) continue;
        const T mx = fe[0 * ninst + g], my = fe[1 * ninst + g], a = fe[2 * ninst + g],
                b = fe[3 * ninst + g], c = fe[4 * ninst + g], o = fe[5 * ninst + g];
        int x0, x1, y0, y1;
        if (!PixelBox<T>(mx, my, a, b, c, o, ox[t], oy[t], &x0, &x1, &y0, &y1)) continue;
        for (int py = y0; py < y1; ++py) {
          const T dy = (my - oy[t]) - (T(py) + T(0.5));
          for (int px = x0; px < x1; ++px) {
            const int p = py * kTile + px;
            if (done[p]) continue;
            const T dx = (mx - ox[t]) - (T(px) + T(0.5));
            const T sigma = T(0.5) * (a * dx * dx + c * dy * dy) + b * dx * dy;
            if (sigma < T(0)) continue;
            const T alpha = std::min(max_alpha, o * std::exp(-sigma));
            if (alpha < Consts<T>::kAlphaMin) continue;
            const T t_next = tr[p] * (T(1) - alpha);
            if (t_next <= Consts<T>::kTransMin) { done[p] = 1; ++n_done; continue; }
            const T w = alpha * tr[p];
            for (int64_t f = 0; f < nf; ++f) ac[f * kPix + p] += w * fe[(kGeom + f) * ninst + g];
            tr[p] = t_next;
            ls[p] = static_cast<int32_t>(k);
          }
        }
      }
      std::copy(tr.begin(), tr.end(), out_t + t * kPix);
      std::copy(ls.begin(), ls.end(), out_last + t * kPix);
      for (int64_t f = 0; f < nf; ++f)
        std::copy(ac.begin() + f * kPix, ac.begin() + (f + 1) * kPix,
                  out_acc + (f * nt + t) * kPix);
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
  const int64_t nrow = fd[0], ninst = fd[1], nf = nrow - kGeom;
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
    std::vector<T> tcur(kPix), behind(nf * kPix);
    std::vector<T> d(nrow);
    for (int64_t t = lo; t < hi; ++t) {
      const T* tf_t = tf + t * kPix;
      const int32_t* ls_t = lst + t * kPix;
      const T* gt_t = gt + t * kPix;
      int32_t max_last = -1;
      for (int p = 0; p < kPix; ++p) max_last = std::max(max_last, ls_t[p]);
      std::copy(tf_t, tf_t + kPix, tcur.begin());
      std::fill(behind.begin(), behind.end(), T(0));
      const int64_t n = std::min<int64_t>(std::min<int64_t>(cnt[t], kmax), max_last + 1);
      for (int64_t k = n - 1; k >= 0; --k) {
        const int64_t g = tab[k * nt + t];
        if (g < 0 || g >= ninst) continue;
        const T mx = fe[0 * ninst + g], my = fe[1 * ninst + g], a = fe[2 * ninst + g],
                b = fe[3 * ninst + g], c = fe[4 * ninst + g], o = fe[5 * ninst + g];
        int x0, x1, y0, y1;
        if (!PixelBox<T>(mx, my, a, b, c, o, ox[t], oy[t], &x0, &x1, &y0, &y1)) continue;
        std::fill(d.begin(), d.end(), T(0));
        bool any = false;
        for (int py = y0; py < y1; ++py) {
          const T dy = (my - oy[t]) - (T(py) + T(0.5));
          for (int px = x0; px < x1; ++px) {
            const int p = py * kTile + px;
            if (k > ls_t[p]) continue;
            const T dx = (mx - ox[t]) - (T(px) + T(0.5));
            const T sigma = T(0.5) * (a * dx * dx + c * dy * dy) + b * dx * dy;
            if (sigma < T(0)) continue;
            const T gauss = std::exp(-sigma);
            const T raw = o * gauss;
            const T alpha = std::min(max_alpha, raw);
            if (alpha < Consts<T>::kAlphaMin) continue;
            any = true;
            const T ra = T(1) / (T(1) - alpha);
            const T t_i = tcur[p] * ra;
            const T w = alpha * t_i;
            T d_alpha = -gt_t[p] * tf_t[p] * ra;
            for (int64_t f = 0; f < nf; ++f) {
              const T gf = ga[(f * nt + t) * kPix + p];
              const T ff = fe[(kGeom + f) * ninst + g];
              d_alpha += gf * (ff * t_i - behind[f * kPix + p] * ra);
              d[kGeom + f] += w * gf;
              behind[f * kPix + p] += w * ff;
            }
            tcur[p] = t_i;
            if (raw <= max_alpha) {
              const T d_sigma = -o * gauss * d_alpha;
              d[0] += d_sigma * (a * dx + b * dy);
              d[1] += d_sigma * (b * dx + c * dy);
              d[2] += d_sigma * T(0.5) * dx * dx;
              d[3] += d_sigma * dx * dy;
              d[4] += d_sigma * T(0.5) * dy * dy;
              d[5] += gauss * d_alpha;
            }
          }
        }
        if (any)
          for (int64_t r = 0; r < nrow; ++r) grad[r * ninst + g] += d[r];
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
