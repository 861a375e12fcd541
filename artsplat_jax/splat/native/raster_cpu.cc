// Native CPU rasterizer core for `render` (XLA FFI custom calls): CSR tile binning and the
// tiled compositor, forward and backward, reading the projection kernel's instance records
// (project_cpu.cc) and writing image-layout maps, so that the CPU path needs no XLA
// transposes or gathers between the stages.
//
// Semantics are those of composite.py (gsplat "classic", the XLA twin): per pixel, front to
// back, sigma = 1/2 (a dx^2 + c dy^2) + b dx dy, skip sigma < 0; alpha = min(max_alpha,
// o exp(-sigma)), skip alpha < 1/255; stop (exclusively) when T (1 - alpha) <= 1e-4.
//
// Speed: every entry visits only the 8-pixel half rows of its tile that its (slightly
// widened) alpha >= 1/255 ellipse can reach; the exact per-pixel test then decides, so the
// windows never change a result. The 8-lane loops have fixed trip counts and no calls, so GCC
// vectorises them (AVX2: one register per half row). Tiles run on all cores: the forward
// hands out tiles dynamically (each tile writes only its own pixels: deterministic); the
// backward gives each thread a contiguous, count-balanced range of tiles and its own gradient
// buffer, and the buffers are summed in thread order (deterministic for a given core count).
//
// Layouts (row-major):
//   rec     [I, 12]   mx, my, a, b, c, o, r, g, b, depth, L, ey (see project_cpu.cc)
//   list    [cap]     instance ids, tile after tile, each tile front to back (CSR)
//   offsets [nt + 1]  tile t owns list[offsets[t] : offsets[t + 1]]; counts [nt] exact
//   acc [C, H, W, 4] (rgb, depth), trans [C, H, W], last [C, H, W] int32 (-1: none blended;
//   else the index of the last blended entry within its tile's list)

#include <algorithm>
#include <atomic>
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
constexpr int kHalf = 8;
constexpr int kRec = 12;
constexpr int kNF = 4;
constexpr int kGrad = 10;  // differentiable record columns
constexpr int kPrefetch = 6;

// Pixel-centre offsets within a tile row; dx = (mx - ox) - (px + 0.5) exactly as the XLA twin
// rounds it.
template <typename T>
struct Lanes {
  alignas(64) static constexpr T x[kTile] = {0.5, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 7.5,
                                            8.5, 9.5, 10.5, 11.5, 12.5, 13.5, 14.5, 15.5};
};

template <typename T>
struct Consts {
  static constexpr T kAlphaMin = T(1.0) / T(255.0);
  static constexpr T kTransMin = T(1e-4);
};

int HwThreads() {
  int hw = static_cast<int>(std::thread::hardware_concurrency());
  return std::max(1, std::min(hw, 8));
}

template <typename Fn>
void RunThreads(int threads, Fn fn) {
  if (threads <= 1) { fn(0); return; }
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back([=] { fn(t); });
  fn(0);
  for (auto& th : pool) th.join();
}

// exp(x) of the generic (float64) half-row kernels; float32 uses ExpNegV below.
inline double ExpNeg(double x) { return std::exp(x); }

// One entry's geometry relative to a tile, and the rows / half rows it can reach.
template <typename T>
struct Entry {
  T mxo, myo, a, b, c, o, l2, f[kNF];
  T det, ba, a2;   // conic determinant, b / a, a^2 (row windows without divisions)
  bool ellipse;    // a > 0 and det > 0 (else every half row is evaluated)
  int y0, y1;
};

template <typename T>
inline bool LoadEntry(const T* r, T ox, T oy, Entry<T>& e) {
  e.o = r[5];
  if (!(e.o >= Consts<T>::kAlphaMin)) return false;
  e.mxo = r[0] - ox;
  e.myo = r[1] - oy;
  e.a = r[2];
  e.b = r[3];
  e.c = r[4];
  for (int q = 0; q < kNF; ++q) e.f[q] = r[6 + q];
  e.l2 = r[10];
  e.det = e.a * e.c - e.b * e.b;
  e.ellipse = (e.a > T(0)) & (e.det > T(0));
  e.ba = e.ellipse ? e.b / e.a : T(0);
  e.a2 = e.a * e.a;
  const T ey = r[11];
  const T fy0 = std::floor(e.myo - ey - T(0.5)), fy1 = std::ceil(e.myo + ey - T(0.5)) + T(1);
  e.y0 = static_cast<int>(std::max(T(0), std::min(T(kTile), fy0)));
  e.y1 = static_cast<int>(std::max(T(0), std::min(T(kTile), fy1)));
  if (!(fy0 == fy0) || !(fy1 == fy1)) { e.y0 = 0; e.y1 = kTile; }
  return e.y0 < e.y1;
}

// Which 8-pixel halves of row dy the ellipse a dx^2 + 2 b dx dy + c dy^2 <= l2 can reach
// (bit 0: pixels 0-7, bit 1: 8-15), widened by one pixel; 3 when undecidable. The row's
// chord is centred at pixel index cen with half-width sqrt(disc) / a; a half [lo, hi] is
// reached when its distance d from cen satisfies d - 1 <= sqrt(disc) / a, tested squared.
template <typename T>
inline int HalfMask(const Entry<T>& e, T dy) {
  if (!e.ellipse) return 3;
  const T disc = e.a * e.l2 - e.det * dy * dy;
  if (disc < T(0)) return 0;
  const T cen = e.mxo - T(0.5) + e.ba * dy;
  if (!(cen == cen) || !(disc == disc)) return 3;
  const T d0 = std::max(T(0), std::max(-cen, cen - T(kHalf))) - T(1);
  const T d1 = std::max(T(0), std::max(T(kHalf) - cen, cen - T(kTile))) - T(1);
  int m = 0;
  if (d0 <= T(0) || d0 * d0 * e.a2 <= disc) m |= 1;
  if (d1 <= T(0) || d1 * d1 * e.a2 <= disc) m |= 2;
  return m;
}

// ------------------------------------------------------------------------------------------
// Half-row kernels (8 pixels of one tile row). The generic version is plain scalar code
// (used for float64); float32 uses GCC vector extensions, so the 8 lanes are one AVX2
// register (two SSE registers on older CPUs) with blends instead of the masked stores GCC's
// auto-vectoriser emits for the conditional updates (slow on AMD). Same operations in the
// same order per pixel, so both give the scalar semantics of the XLA twin.

// Returns true when every pixel of the half row has terminated.
template <typename T>
inline bool FwdHalf(const Entry<T>& e, T dy, const T* lx, T max_alpha, int32_t kl, T* trp,
                   int32_t* dn, int32_t* lp, T (*acp)[kPix], int base) {
  alignas(64) T w8[kHalf];
  for (int px = 0; px < kHalf; ++px) {
    const T dx = e.mxo - lx[px];
    const T sigma = T(0.5) * (e.a * dx * dx + e.c * dy * dy) + e.b * dx * dy;
    const T alpha = std::min(max_alpha, e.o * ExpNeg(-std::max(sigma, T(0))));
    const bool ok = (sigma >= T(0)) & (alpha >= Consts<T>::kAlphaMin) & (dn[px] == 0);
    const T t_next = trp[px] * (T(1) - alpha);
    const bool stop = ok & (t_next <= Consts<T>::kTransMin);
    const bool blend = ok & !stop;
    w8[px] = blend ? alpha * trp[px] : T(0);
    trp[px] = blend ? t_next : trp[px];
    dn[px] = stop ? -1 : dn[px];
    lp[px] = blend ? kl : lp[px];
  }
  for (int q = 0; q < kNF; ++q)
    for (int px = 0; px < kHalf; ++px) acp[q][base + px] += w8[px] * e.f[q];
  bool all_done = true;
  for (int px = 0; px < kHalf; ++px) all_done &= dn[px] != 0;
  return all_done;
}

typedef float v8f __attribute__((vector_size(32)));
typedef int32_t v8i __attribute__((vector_size(32)));

inline v8f LoadV(const float* p) { v8f v; std::memcpy(&v, p, sizeof(v)); return v; }
inline v8i LoadV(const int32_t* p) { v8i v; std::memcpy(&v, p, sizeof(v)); return v; }
inline void StoreV(float* p, v8f v) { std::memcpy(p, &v, sizeof(v)); }
inline void StoreV(int32_t* p, v8i v) { std::memcpy(p, &v, sizeof(v)); }
inline v8f Splat(float x) { return v8f{} + x; }

// exp(x) for x <= 0 on 8 lanes without branches or libm calls, so that the lane loops
// vectorise (Cephes expf: range reduction by ln 2 and a degree-6 polynomial, ~1 ulp; floor via
// truncate-and-fix).
inline v8f ExpNegV(v8f x) {
  x = x < -87.0f ? Splat(-87.0f) : x;
  const v8f y = x * 1.44269504088896341f + 0.5f;
  v8f n = __builtin_convertvector(__builtin_convertvector(y, v8i), v8f);
  n = n > y ? n - 1.0f : n;
  const v8f r = x - n * 0.693359375f + n * 2.12194440e-4f;
  v8f p = Splat(1.9875691500e-4f);
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  const v8f yy = p * r * r + r + 1.0f;
  const v8i bits = (__builtin_convertvector(n, v8i) + 127) << 23;
  v8f scale;
  std::memcpy(&scale, &bits, sizeof(scale));
  return yy * scale;
}

inline v8f Select(v8i m, v8f a, v8f b) { return m ? a : b; }

template <>
inline bool FwdHalf<float>(const Entry<float>& e, float dy, const float* lx, float max_alpha,
                          int32_t kl, float* trp, int32_t* dn, int32_t* lp,
                          float (*acp)[kPix], int base) {
  const v8f dx = e.mxo - LoadV(lx);
  // sigma = 1/2 (a dx^2 + c dy^2) + b dx dy, factored to two FMAs per lane (rounding
  // differs from the XLA twin's by an ulp or so).
  const v8f sigma = dx * (0.5f * e.a * dx + e.b * dy) + 0.5f * e.c * dy * dy;
  const v8f zero = Splat(0.0f);
  const v8f raw = e.o * ExpNegV(-(sigma > zero ? sigma : zero));
  const v8f alpha = raw < max_alpha ? raw : Splat(max_alpha);
  const v8i d = LoadV(dn);
  const v8i ok = (sigma >= 0.0f) & (alpha >= Consts<float>::kAlphaMin) & (d == 0);
  const v8f tv = LoadV(trp);
  const v8f t_next = tv * (1.0f - alpha);
  const v8i stop = ok & (t_next <= Consts<float>::kTransMin);
  const v8i blend = ok & ~stop;
  const v8f w = Select(blend, alpha * tv, zero);
  StoreV(trp, Select(blend, t_next, tv));
  const v8i dnew = d | stop;
  StoreV(dn, dnew);
  const v8i l = LoadV(lp);
  StoreV(lp, blend ? v8i{} + kl : l);
  for (int q = 0; q < kNF; ++q) {
    float* a = acp[q] + base;
    StoreV(a, LoadV(a) + w * e.f[q]);
  }
  // All 8 lanes done <=> the AND of the mask words is all ones (cheaper than a lane count).
  uint64_t w4[4];
  std::memcpy(w4, &dnew, sizeof(w4));
  return (w4[0] & w4[1] & w4[2] & w4[3]) == ~uint64_t(0);
}

// Backward half row: accumulates the 10 partial derivatives per lane into dl.
template <typename T>
inline void BwdHalf(const Entry<T>& e, T dy, const T* lx, T max_alpha, int32_t k32,
                    const int32_t* ls, T* tcur, const T* tterm, T (*behind)[kPix],
                    const T (*gac)[kPix], int base, T (*dl)[kHalf]) {
  for (int px = 0; px < kHalf; ++px) {
    const int p = base + px;
    const T dx = e.mxo - lx[px];
    const T sigma = T(0.5) * (e.a * dx * dx + e.c * dy * dy) + e.b * dx * dy;
    const T gauss = ExpNeg(-std::max(sigma, T(0)));
    const T raw = e.o * gauss;
    const T alpha = std::min(max_alpha, raw);
    const bool active = (sigma >= T(0)) & (alpha >= Consts<T>::kAlphaMin) & (k32 <= ls[p]);
    const T ra = T(1) / (T(1) - alpha);
    const T t_i = tcur[p] * ra;
    const T w = active ? alpha * t_i : T(0);
    T d_alpha = -tterm[p] * ra;
    for (int q = 0; q < kNF; ++q) {
      d_alpha += gac[q][p] * (e.f[q] * t_i - behind[q][p] * ra);
      dl[6 + q][px] += w * gac[q][p];
      behind[q][p] += w * e.f[q];
    }
    tcur[p] = active ? t_i : tcur[p];
    // The max_alpha clamp has zero derivative where it is active (as gsplat).
    const T da = (active & (raw <= max_alpha)) ? d_alpha : T(0);
    const T ds = -e.o * gauss * da;
    dl[0][px] += ds * (e.a * dx + e.b * dy);
    dl[1][px] += ds * (e.b * dx + e.c * dy);
    dl[2][px] += ds * T(0.5) * dx * dx;
    dl[3][px] += ds * dx * dy;
    dl[4][px] += ds * T(0.5) * dy * dy;
    dl[5][px] += gauss * da;
  }
}

template <>
inline void BwdHalf<float>(const Entry<float>& e, float dy, const float* lx, float max_alpha,
                           int32_t k32, const int32_t* ls, float* tcur, const float* tterm,
                           float (*behind)[kPix], const float (*gac)[kPix], int base,
                           float (*dl)[kHalf]) {
  const v8f zero = Splat(0.0f);
  const v8f dx = e.mxo - LoadV(lx);
  const v8f sigma = dx * (0.5f * e.a * dx + e.b * dy) + 0.5f * e.c * dy * dy;
  const v8f gauss = ExpNegV(-(sigma > zero ? sigma : zero));
  const v8f raw = e.o * gauss;
  const v8f alpha = raw < max_alpha ? raw : Splat(max_alpha);
  const v8i active = (sigma >= 0.0f) & (alpha >= Consts<float>::kAlphaMin) &
                     ((v8i{} + k32) <= LoadV(ls + base));
  const v8f ra = 1.0f / (1.0f - alpha);
  const v8f tc = LoadV(tcur + base);
  const v8f t_i = tc * ra;
  const v8f w = Select(active, alpha * t_i, zero);
  v8f d_alpha = -LoadV(tterm + base) * ra;
  for (int q = 0; q < kNF; ++q) {
    const v8f g = LoadV(gac[q] + base);
    const v8f bh = LoadV(behind[q] + base);
    d_alpha += g * (e.f[q] * t_i - bh * ra);
    StoreV(dl[6 + q], LoadV(dl[6 + q]) + w * g);
    StoreV(behind[q] + base, bh + w * e.f[q]);
  }
  StoreV(tcur + base, Select(active, t_i, tc));
  // The max_alpha clamp has zero derivative where it is active (as gsplat).
  const v8f da = Select(active & (raw <= max_alpha), d_alpha, zero);
  const v8f ds = -e.o * gauss * da;
  StoreV(dl[0], LoadV(dl[0]) + ds * (e.a * dx + e.b * dy));
  StoreV(dl[1], LoadV(dl[1]) + ds * (e.b * dx + e.c * dy));
  StoreV(dl[2], LoadV(dl[2]) + ds * 0.5f * dx * dx);
  StoreV(dl[3], LoadV(dl[3]) + ds * dx * dy);
  StoreV(dl[4], LoadV(dl[4]) + ds * 0.5f * dy * dy);
  StoreV(dl[5], LoadV(dl[5]) + gauss * da);
}

// ------------------------------------------------------------------------------------------
// Binning: exact counts, CSR offsets (per-tile lists truncated at tile_capacity, the whole
// buffer at capacity, exactly like the XLA pair buffer), and a stable depth order.

inline uint32_t FloatKey(float v) {
  if (v == 0.0f) v = 0.0f;  // -0 sorts with +0 (they compare equal)
  uint32_t u;
  std::memcpy(&u, &v, 4);
  return (u & 0x80000000u) ? ~u : (u | 0x80000000u);
}

// Stable LSD radix sort of `order` by the float keys (3 passes of 11 bits).
void RadixSortByKey(std::vector<int32_t>& order, const std::vector<uint32_t>& key_of) {
  const size_t n = order.size();
  std::vector<int32_t> tmp(n);
  std::vector<uint32_t> k0(n), k1(n);
  for (size_t i = 0; i < n; ++i) k0[i] = key_of[order[i]];
  for (int pass = 0; pass < 3; ++pass) {
    const int shift = pass * 11;
    size_t hist[2049] = {0};
    for (size_t i = 0; i < n; ++i) ++hist[((k0[i] >> shift) & 2047u) + 1];
    for (int b = 0; b < 2048; ++b) hist[b + 1] += hist[b];
    for (size_t i = 0; i < n; ++i) {
      const size_t pos = hist[(k0[i] >> shift) & 2047u]++;
      tmp[pos] = order[i];
      k1[pos] = k0[i];
    }
    order.swap(tmp);
    k0.swap(k1);
  }
}

template <typename T, ffi::DataType DT>
ffi::Error BinCsr(ffi::Buffer<ffi::S32> rects, ffi::Buffer<DT> recs,
                  ffi::ResultBuffer<ffi::S32> list_out, ffi::ResultBuffer<ffi::S32> off_out,
                  ffi::ResultBuffer<ffi::S32> cnt_out, int64_t n_per_cam, int64_t grid_w,
                  int64_t tiles_per_cam, int64_t tile_capacity) {
  const int64_t ninst = recs.dimensions()[0];
  const int64_t cap = list_out->dimensions()[0];
  const int64_t nt = cnt_out->dimensions()[0];
  const int32_t* r = rects.typed_data();
  const T* rec = recs.typed_data();
  int32_t* list = list_out->typed_data();
  int32_t* off = off_out->typed_data();
  int32_t* cnt = cnt_out->typed_data();
  std::fill(cnt, cnt + nt, 0);
  std::vector<int32_t> order;
  order.reserve(static_cast<size_t>(ninst));
  for (int64_t i = 0; i < ninst; ++i) {
    const int32_t x0 = r[4 * i], x1 = r[4 * i + 1], y0 = r[4 * i + 2], y1 = r[4 * i + 3];
    if (x1 <= x0 || y1 <= y0) continue;
    order.push_back(static_cast<int32_t>(i));
    const int64_t base = (n_per_cam > 0 ? i / n_per_cam : 0) * tiles_per_cam;
    for (int32_t ty = y0; ty < y1; ++ty)
      for (int32_t tx = x0; tx < x1; ++tx) ++cnt[base + ty * grid_w + tx];
  }
  off[0] = 0;
  for (int64_t t = 0; t < nt; ++t) {
    const int64_t keep = std::min<int64_t>(cnt[t], tile_capacity);
    off[t + 1] = static_cast<int32_t>(std::min<int64_t>(cap, off[t] + keep));
  }
  if constexpr (sizeof(T) == 4) {
    std::vector<uint32_t> key(static_cast<size_t>(ninst), 0);
    for (const int32_t i : order) key[i] = FloatKey(rec[i * kRec + 9]);
    RadixSortByKey(order, key);
  } else {
    std::stable_sort(order.begin(), order.end(), [rec](int32_t u, int32_t v) {
      return rec[u * kRec + 9] < rec[v * kRec + 9];
    });
  }
  std::vector<int32_t> cursor(static_cast<size_t>(nt), 0);
  for (const int32_t i : order) {
    const int32_t x0 = r[4 * i], x1 = r[4 * i + 1], y0 = r[4 * i + 2], y1 = r[4 * i + 3];
    const int64_t base = (n_per_cam > 0 ? i / n_per_cam : 0) * tiles_per_cam;
    for (int32_t ty = y0; ty < y1; ++ty)
      for (int32_t tx = x0; tx < x1; ++tx) {
        const int64_t t = base + ty * grid_w + tx;
        const int64_t pos = off[t] + cursor[t];
        if (pos < off[t + 1]) list[pos] = i;
        ++cursor[t];
      }
  }
  // Unused tail slots: a sentinel that no kernel reads (lists end at offsets[nt]).
  std::fill(list + off[nt], list + cap, static_cast<int32_t>(ninst));
  return ffi::Error::Success();
}

// ------------------------------------------------------------------------------------------
// Tile layout of the [C, H, W] maps (both compositor handlers): ceil(W / 16) x ceil(H / 16)
// tiles per camera, tile t = cam * tiles_per_cam + ty * grid_w + tx.
struct TileLayout {
  int64_t ncam, height, width, grid_w, tiles_per_cam, num_tiles;

  // Camera and top-left pixel of tile t.
  void Origin(int64_t t, int64_t& cam, int64_t& x0, int64_t& y0) const {
    cam = t / tiles_per_cam;
    const int64_t tt = t % tiles_per_cam;
    x0 = (tt % grid_w) * kTile;
    y0 = (tt / grid_w) * kTile;
  }
  // Threads to run the tiles on.
  int Threads() const {
    return static_cast<int>(std::min<int64_t>(HwThreads(), std::max<int64_t>(num_tiles, 1)));
  }
};

// Layout of maps with dimensions `dims` = [C, H, W], checked against the CSR offsets.
inline ffi::Error MakeTileLayout(ffi::Span<const int64_t> dims,
                                 const ffi::Buffer<ffi::S32>& offsets, TileLayout& lay) {
  lay.ncam = dims[0];
  lay.height = dims[1];
  lay.width = dims[2];
  lay.grid_w = (lay.width + kTile - 1) / kTile;
  lay.tiles_per_cam = lay.grid_w * ((lay.height + kTile - 1) / kTile);
  lay.num_tiles = lay.ncam * lay.tiles_per_cam;
  if (offsets.dimensions()[0] != lay.num_tiles + 1)
    return ffi::Error::InvalidArgument("offsets must have C * tiles + 1 entries");
  return ffi::Error::Success();
}

// ------------------------------------------------------------------------------------------
// Forward.

template <typename T>
void ForwardTile(const T* rec, const int32_t* list, int64_t beg, int64_t end, int64_t ninst,
                 T ox, T oy, int nx, int ny, T max_alpha, T* tr, T (*ac)[kPix], int32_t* ls) {
  alignas(64) int32_t done[kPix];  // -1 once the pixel has terminated
  bool live[2 * kTile];  // half row still has a pixel that has not terminated
  std::fill(tr, tr + kPix, T(1));
  std::fill(&ac[0][0], &ac[0][0] + kNF * kPix, T(0));
  std::fill(ls, ls + kPix, -1);
  // Pixels of an edge tile outside the image (nx x ny is the inside) are cropped from every
  // output: mark them terminated so that they never keep the tile's loop going.
  for (int py = 0; py < kTile; ++py)
    for (int px = 0; px < kTile; ++px) done[py * kTile + px] = (px < nx && py < ny) ? 0 : -1;
  int n_live = 0;
  for (int hr = 0; hr < 2 * kTile; ++hr) {
    live[hr] = (hr / 2) < ny && (hr % 2) * kHalf < nx;
    n_live += live[hr];
  }
  Entry<T> e;
  for (int64_t k = beg; k < end && n_live > 0; ++k) {
    if (k + kPrefetch < end) {
      const int64_t gp = list[k + kPrefetch];
      if (gp >= 0 && gp < ninst) __builtin_prefetch(rec + gp * kRec);
    }
    const int64_t g = list[k];
    if (g < 0 || g >= ninst) continue;
    if (!LoadEntry<T>(rec + g * kRec, ox, oy, e)) continue;
    const int32_t kl = static_cast<int32_t>(k - beg);
    for (int py = e.y0; py < e.y1; ++py) {
      if (!live[2 * py] && !live[2 * py + 1]) continue;
      const T dy = e.myo - (T(py) + T(0.5));
      const int mask = HalfMask<T>(e, dy);
      for (int h = 0; h < 2; ++h) {
        if (!(mask & (1 << h)) || !live[2 * py + h]) continue;
        const int base = py * kTile + h * kHalf;
        if (FwdHalf<T>(e, dy, Lanes<T>::x + h * kHalf, max_alpha, kl, tr + base, done + base,
                       ls + base, ac, base)) {
          live[2 * py + h] = false;
          --n_live;
        }
      }
    }
  }
}

template <typename T, ffi::DataType DT>
ffi::Error RasterFwd(ffi::Buffer<DT> recs, ffi::Buffer<ffi::S32> lists,
                     ffi::Buffer<ffi::S32> offsets, ffi::ResultBuffer<DT> acc_out,
                     ffi::ResultBuffer<DT> trans_out, ffi::ResultBuffer<ffi::S32> last_out,
                     T max_alpha) {
  TileLayout lay;
  const ffi::Error err = MakeTileLayout(trans_out->dimensions(), offsets, lay);
  if (err.failure()) return err;
  const int64_t ninst = recs.dimensions()[0];
  const int64_t height = lay.height, width = lay.width, nt = lay.num_tiles;
  const T* rec = recs.typed_data();
  const int32_t* list = lists.typed_data();
  const int32_t* off = offsets.typed_data();
  T* acc = acc_out->typed_data();
  T* trans = trans_out->typed_data();
  int32_t* last = last_out->typed_data();
  std::atomic<int64_t> next{0};
  RunThreads(lay.Threads(), [&](int) {
    alignas(64) T tr[kPix];
    alignas(64) T ac[kNF][kPix];
    alignas(64) int32_t ls[kPix];
    for (int64_t t = next.fetch_add(1); t < nt; t = next.fetch_add(1)) {
      int64_t cam, x0, y0;
      lay.Origin(t, cam, x0, y0);
      const int64_t ny = std::min<int64_t>(kTile, height - y0);
      const int64_t nx = std::min<int64_t>(kTile, width - x0);
      ForwardTile<T>(rec, list, off[t], off[t + 1], ninst, T(x0), T(y0), static_cast<int>(nx),
                     static_cast<int>(ny), max_alpha, tr, ac, ls);
      for (int64_t py = 0; py < ny; ++py) {
        const int64_t row = (cam * height + y0 + py) * width + x0;
        for (int64_t px = 0; px < nx; ++px) {
          const int p = static_cast<int>(py * kTile + px);
          trans[row + px] = tr[p];
          last[row + px] = ls[p];
          for (int q = 0; q < kNF; ++q) acc[(row + px) * kNF + q] = ac[q][p];
        }
      }
    }
  });
  return ffi::Error::Success();
}

// ------------------------------------------------------------------------------------------
// Backward: walk each tile's list in reverse from the last blended entry, recovering the
// transmittance by division (T_i = T_{i+1} / (1 - alpha_i)), and reduce the 10 partial
// derivatives of every entry over its pixels. No per-pair residuals.

template <typename T>
void BackwardTile(const T* rec, const int32_t* list, int64_t beg, int64_t end, int64_t ninst,
                  T ox, T oy, T max_alpha, const T* tf, const int32_t* ls, const T (*gac)[kPix],
                  const T* gtr, T* grad) {
  alignas(64) T tcur[kPix];
  alignas(64) T tterm[kPix];
  alignas(64) T behind[kNF][kPix];
  alignas(64) T dl[kGrad][kHalf];
  int half_last[2 * kTile];
  int32_t max_last = -1;
  for (int hr = 0; hr < 2 * kTile; ++hr) {
    int32_t m = -1;
    for (int px = 0; px < kHalf; ++px) m = std::max(m, ls[hr * kHalf + px]);
    half_last[hr] = m;
    max_last = std::max(max_last, m);
  }
  for (int p = 0; p < kPix; ++p) {
    tcur[p] = tf[p];
    tterm[p] = gtr[p] * tf[p];  // dL/dT_final * T_final
  }
  std::fill(&behind[0][0], &behind[0][0] + kNF * kPix, T(0));
  const int64_t n = std::min<int64_t>(end - beg, int64_t(max_last) + 1);
  Entry<T> e;
  for (int64_t kl = n - 1; kl >= 0; --kl) {
    const int64_t k = beg + kl;
    if (kl >= kPrefetch) {
      const int64_t gp = list[k - kPrefetch];
      if (gp >= 0 && gp < ninst) __builtin_prefetch(rec + gp * kRec);
    }
    const int64_t g = list[k];
    if (g < 0 || g >= ninst) continue;
    if (!LoadEntry<T>(rec + g * kRec, ox, oy, e)) continue;
    const int32_t k32 = static_cast<int32_t>(kl);
    std::fill(&dl[0][0], &dl[0][0] + kGrad * kHalf, T(0));
    bool touched = false;
    for (int py = e.y0; py < e.y1; ++py) {
      if (k32 > half_last[2 * py] && k32 > half_last[2 * py + 1]) continue;
      const T dy = e.myo - (T(py) + T(0.5));
      const int mask = HalfMask<T>(e, dy);
      for (int h = 0; h < 2; ++h) {
        if (!(mask & (1 << h)) || k32 > half_last[2 * py + h]) continue;
        touched = true;
        BwdHalf<T>(e, dy, Lanes<T>::x + h * kHalf, max_alpha, k32, ls, tcur, tterm, behind, gac,
                   py * kTile + h * kHalf, dl);
      }
    }
    if (!touched) continue;
    T* gg = grad + g * kRec;
    for (int r = 0; r < kGrad; ++r) {
      T sum = T(0);
      for (int px = 0; px < kHalf; ++px) sum += dl[r][px];
      gg[r] += sum;
    }
  }
}

template <typename T, ffi::DataType DT>
ffi::Error RasterBwd(ffi::Buffer<DT> recs, ffi::Buffer<ffi::S32> lists,
                     ffi::Buffer<ffi::S32> offsets, ffi::Buffer<DT> trans_in,
                     ffi::Buffer<ffi::S32> last_in, ffi::Buffer<DT> g_acc,
                     ffi::Buffer<DT> g_trans, ffi::ResultBuffer<DT> d_rec, T max_alpha) {
  TileLayout lay;
  const ffi::Error err = MakeTileLayout(trans_in.dimensions(), offsets, lay);
  if (err.failure()) return err;
  const int64_t ninst = recs.dimensions()[0];
  const int64_t height = lay.height, width = lay.width, nt = lay.num_tiles;
  const T* rec = recs.typed_data();
  const int32_t* list = lists.typed_data();
  const int32_t* off = offsets.typed_data();
  const T* tfin = trans_in.typed_data();
  const int32_t* lst = last_in.typed_data();
  const T* ga = g_acc.typed_data();
  const T* gt = g_trans.typed_data();
  T* out = d_rec->typed_data();
  const int64_t total = ninst * kRec;

  // Contiguous tile ranges of about equal work (list lengths + a constant per tile).
  const int threads = lay.Threads();
  std::vector<int64_t> bounds(threads + 1, nt);
  bounds[0] = 0;
  {
    const double work = double(off[nt]) + 64.0 * double(nt);
    double cum = 0;
    int b = 1;
    for (int64_t t = 0; t < nt && b < threads; ++t) {
      cum += double(off[t + 1] - off[t]) + 64.0;
      while (b < threads && cum >= work * b / threads) bounds[b++] = t + 1;
    }
  }
  std::vector<std::vector<T>> partial(threads > 1 ? threads - 1 : 0);
  RunThreads(threads, [&](int tid) {
    T* grad;
    if (tid == 0) {
      grad = out;
      std::fill(out, out + total, T(0));
    } else {
      partial[tid - 1].assign(static_cast<size_t>(total), T(0));
      grad = partial[tid - 1].data();
    }
    alignas(64) T tf[kPix];
    alignas(64) int32_t ls[kPix];
    alignas(64) T gac[kNF][kPix];
    alignas(64) T gtr[kPix];
    for (int64_t t = bounds[tid]; t < bounds[tid + 1]; ++t) {
      if (off[t + 1] <= off[t]) continue;
      int64_t cam, x0, y0;
      lay.Origin(t, cam, x0, y0);
      // Pixels outside the image (edge tiles): no cotangent and nothing to walk back.
      for (int py = 0; py < kTile; ++py)
        for (int px = 0; px < kTile; ++px) {
          const int p = py * kTile + px;
          const int64_t y = y0 + py, x = x0 + px;
          if (y < height && x < width) {
            const int64_t i = (cam * height + y) * width + x;
            tf[p] = tfin[i];
            ls[p] = lst[i];
            gtr[p] = gt[i];
            for (int q = 0; q < kNF; ++q) gac[q][p] = ga[i * kNF + q];
          } else {
            tf[p] = T(1);
            ls[p] = -1;
            gtr[p] = T(0);
            for (int q = 0; q < kNF; ++q) gac[q][p] = T(0);
          }
        }
      BackwardTile<T>(rec, list, off[t], off[t + 1], ninst, T(x0), T(y0), max_alpha, tf, ls,
                      gac, gtr, grad);
    }
  });
  if (threads > 1) {
    // Fixed-order sum of the per-thread buffers, split over index ranges.
    const int64_t chunk = (total + threads - 1) / threads;
    RunThreads(threads, [&](int tid) {
      const int64_t lo = tid * chunk, hi = std::min(total, lo + chunk);
      for (const auto& part : partial)
        for (int64_t i = lo; i < hi; ++i) out[i] += part[i];
    });
  }
  return ffi::Error::Success();
}

}  // namespace

#define ARTSPLAT_BIND_BINCSR(DT)                                                          \
  ffi::Ffi::Bind()                                                                        \
      .Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<DT>>()                                \
      .Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>() \
      .Attr<int64_t>("n_per_cam").Attr<int64_t>("grid_w").Attr<int64_t>("tiles_per_cam")  \
      .Attr<int64_t>("tile_capacity")

XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatBinCsrF32, (BinCsr<float, ffi::F32>),
                              ARTSPLAT_BIND_BINCSR(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatBinCsrF64, (BinCsr<double, ffi::F64>),
                              ARTSPLAT_BIND_BINCSR(ffi::F64));

#define ARTSPLAT_BIND_RFWD(DT)                                                            \
  ffi::Ffi::Bind()                                                                        \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::S32>>()   \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<ffi::S32>>()

#define ARTSPLAT_BIND_RBWD(DT)                                                            \
  ffi::Ffi::Bind()                                                                        \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::S32>>()   \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<DT>>()         \
      .Arg<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()

XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatRasterFwdF32, (RasterFwd<float, ffi::F32>),
                              ARTSPLAT_BIND_RFWD(ffi::F32).Attr<float>("max_alpha"));
XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatRasterFwdF64, (RasterFwd<double, ffi::F64>),
                              ARTSPLAT_BIND_RFWD(ffi::F64).Attr<double>("max_alpha"));
XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatRasterBwdF32, (RasterBwd<float, ffi::F32>),
                              ARTSPLAT_BIND_RBWD(ffi::F32).Attr<float>("max_alpha"));
XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatRasterBwdF64, (RasterBwd<double, ffi::F64>),
                              ARTSPLAT_BIND_RBWD(ffi::F64).Attr<double>("max_alpha"));
