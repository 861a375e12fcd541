// Native CPU projection + SH colour (XLA FFI custom calls), forward and hand-written VJP.
//
// Twin of projection.project_gaussians + sh.sh_to_color (the XLA reference, which also runs on
// GPU/TPU): same culling, same opacity-aware screen boxes, same tile rectangles as
// tiles.tile_rects, same masking of culled Gaussians (finite placeholders, zero gradients).
// The backward pass recomputes the per-Gaussian forward quantities from the inputs (and takes
// validity and the colour clamp from the forward's records) and applies the chain rule by hand,
// one function per forward stage (ShColorVjp, ScreenVjp, Cov2dVjp, JacobianVjp with ClampVjp,
// CameraFrameVjp, Cov3dVjp, QuatVjp; Backward1 chains them). Camera gradients (viewmat, K) are
// reduced over fixed blocks of Gaussians in double precision and summed in block order, so
// results do not depend on the thread count.
//
// Layouts (row-major): means [N,3], quats [N,4] (w,x,y,z), scales [N,3], opac [N],
// sh [N,K,3], viewmats [C,4,4] world->camera, Ks [C,3,3].
// Outputs: rec [C,N,12] = (mx, my, conic a, b, c, opacity, r, g, b, depth, L, ey) where
// L = 2 ln(255 o) (1 + 1e-4) + 1e-4 is the (slightly widened) Mahalanobis bound of the
// alpha >= 1/255 ellipse and ey its half-height in pixels (+1 px); both are 0 for culled
// Gaussians, are not differentiable, and only speed up the compositor's pixel windows.
// rects [C,N,4] int32 tile rectangles (x0, x1, y0, y1), half-open, empty when culled.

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

constexpr int kRec = 12;
constexpr int kTileSide = 16;
constexpr double kAlphaMin = 1.0 / 255.0;
constexpr double kExtend = 3.33;
constexpr double kMinComp = 0.005;
// The Jacobian's directions are clipped to the image's field of view widened by this fraction
// of the half-FOV tangent on each side (gsplat / projection.py's 0.3; `Clamp` / `ClampVjp`).
constexpr double kClampMargin = 0.3;

// ---------------------------------------------------------------------------------------
// Threads: a fixed block size, so the per-block reductions (and hence the results) are
// independent of how many threads run them.
constexpr int64_t kBlock = 2048;

template <typename Fn>
void ParallelBlocks(int64_t n_blocks, Fn fn) {
  int hw = static_cast<int>(std::thread::hardware_concurrency());
  hw = std::max(1, std::min(hw, 8));
  const int threads = static_cast<int>(std::min<int64_t>(hw, n_blocks));
  if (threads <= 1) {
    for (int64_t b = 0; b < n_blocks; ++b) fn(b);
    return;
  }
  std::atomic<int64_t> next{0};
  auto work = [&] {
    for (int64_t b = next.fetch_add(1); b < n_blocks; b = next.fetch_add(1)) fn(b);
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(work);
  work();
  for (auto& th : pool) th.join();
}

// ---------------------------------------------------------------------------------------
// Real SH basis (degrees 0..4, gsplat/3DGS signs and order); templated so that the same code
// gives values (S = float/double) and directional gradients (S = Dual).
struct Dual {
  double v, dx, dy, dz;
};
inline Dual operator+(Dual a, Dual b) { return {a.v + b.v, a.dx + b.dx, a.dy + b.dy, a.dz + b.dz}; }
inline Dual operator-(Dual a, Dual b) { return {a.v - b.v, a.dx - b.dx, a.dy - b.dy, a.dz - b.dz}; }
inline Dual operator*(Dual a, Dual b) {
  return {a.v * b.v, a.dx * b.v + a.v * b.dx, a.dy * b.v + a.v * b.dy, a.dz * b.v + a.v * b.dz};
}
inline Dual operator*(double s, Dual a) { return {s * a.v, s * a.dx, s * a.dy, s * a.dz}; }
inline Dual operator+(Dual a, double s) { return {a.v + s, a.dx, a.dy, a.dz}; }
inline Dual operator-(Dual a, double s) { return {a.v - s, a.dx, a.dy, a.dz}; }
inline Dual MakeConst(double c, const Dual&) { return {c, 0, 0, 0}; }
template <typename S>
inline S MakeConst(double c, const S&) { return static_cast<S>(c); }

template <typename S>
void ShBasis(S x, S y, S z, int degree, S* out) {
  out[0] = MakeConst(0.28209479177387814, x);
  if (degree < 1) return;
  out[1] = -0.4886025119029199 * y;
  out[2] = 0.4886025119029199 * z;
  out[3] = -0.4886025119029199 * x;
  if (degree < 2) return;
  const S xx = x * x, yy = y * y, zz = z * z;
  out[4] = 1.0925484305920792 * (x * y);
  out[5] = -1.0925484305920792 * (y * z);
  out[6] = 0.31539156525252005 * (2.0 * zz - xx - yy);
  out[7] = -1.0925484305920792 * (x * z);
  out[8] = 0.5462742152960396 * (xx - yy);
  if (degree < 3) return;
  out[9] = -0.5900435899266435 * (y * (3.0 * xx - yy));
  out[10] = 2.890611442640554 * (x * y * z);
  out[11] = -0.4570457994644658 * (y * (4.0 * zz - xx - yy));
  out[12] = 0.3731763325901154 * (z * (2.0 * zz - 3.0 * xx - 3.0 * yy));
  out[13] = -0.4570457994644658 * (x * (4.0 * zz - xx - yy));
  out[14] = 1.445305721320277 * (z * (xx - yy));
  out[15] = -0.5900435899266435 * (x * (xx - 3.0 * yy));
  if (degree < 4) return;
  const S c1 = xx - yy, s1 = 2.0 * (x * y);
  const S c2 = x * c1 - y * s1, s2 = x * s1 + y * c1;
  const S c3 = x * c2 - y * s2, s3 = x * s2 + y * c2;
  const S p6 = 0.9461746957575601 * zz - 0.3153915652525201;
  const S p12 = z * (1.865881662950577 * zz - 1.119528997770346);
  const S d = z * (-4.683325804901025 * zz + 2.007139630671868);
  const S e = 3.31161143515146 * zz - 0.47308734787878;
  const S f = -1.770130769779931 * z;
  out[16] = 0.6258357354491763 * s3;
  out[17] = f * s2;
  out[18] = e * s1;
  out[19] = d * y;
  out[20] = 1.984313483298443 * (z * p12) - 1.006230589874905 * p6;
  out[21] = d * x;
  out[22] = e * c1;
  out[23] = f * c2;
  out[24] = 0.6258357354491763 * c3;
}

template <typename T>
struct Camera {
  T R[3][3], t[3], fx, fy, cx, cy, center[3];
  T lox, hix, loy, hiy;
};

template <typename T>
Camera<T> LoadCamera(const T* vm, const T* k, int64_t width, int64_t height) {
  Camera<T> cam;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) cam.R[i][j] = vm[4 * i + j];
    cam.t[i] = vm[4 * i + 3];
  }
  for (int i = 0; i < 3; ++i)
    cam.center[i] = -(cam.R[0][i] * cam.t[0] + cam.R[1][i] * cam.t[1] + cam.R[2][i] * cam.t[2]);
  cam.fx = k[0];
  cam.fy = k[4];
  cam.cx = k[2];
  cam.cy = k[5];
  const T tanx = T(0.5) * T(width) / cam.fx, tany = T(0.5) * T(height) / cam.fy;
  cam.lox = -(cam.cx / cam.fx + T(kClampMargin) * tanx);
  cam.hix = (T(width) - cam.cx) / cam.fx + T(kClampMargin) * tanx;
  cam.loy = -(cam.cy / cam.fy + T(kClampMargin) * tany);
  cam.hiy = (T(height) - cam.cy) / cam.fy + T(kClampMargin) * tany;
  return cam;
}

struct Settings {
  int64_t width, height, grid_w, grid_h, degree, ncoef;
  double near_, far_, eps2d;
  bool antialiased;
};

// The clamp helper's forward half: v clipped to [lo, hi]; side = -1 / +1 when the low / high
// bound is active, 0 when free (ClampVjp routes the gradient by it).
template <typename T>
inline T Clamp(T v, T lo, T hi, int& side) {
  side = v < lo ? -1 : (v > hi ? 1 : 0);
  return std::min(std::max(v, lo), hi);
}

// Everything the forward computes for one (camera, Gaussian); the backward reuses it.
template <typename T>
struct Fwd {
  T qn[4], qinv;          // normalised quaternion, 1/|q| (0 when q = 0 was replaced)
  bool q_ok;
  T Rq[3][3], M[3][3], Sig[3][3], SigC[3][3];
  T tc[3], tz;             // camera-frame mean
  T xz, yz;                // clamped directions
  int clamp_x, clamp_y;    // -1 low bound, 0 free, +1 high bound
  T J[2][3];
  T sxx0, sxy, syy0;       // undilated 2D covariance (sxy symmetrised)
  T sxx, syy, det_raw, det;
  T conic[3], m2[2];
  T ratio, rho;            // antialiasing compensation (rho = 1 in classic mode)
  bool ratio_free;         // ratio above the compensation floor
  T opac;
  bool valid;
  T dir[3], dnorm_inv;     // SH view direction and 1/|d|
  bool d_ok;
  T rgb_raw[3];            // SH sum + 0.5 before the clamp
};

// with_sh = false skips the SH sum (the backward takes the clamp mask from the forward's
// colours instead of re-reading the coefficients).
template <typename T>
void Forward1(const T* mu, const T* q, const T* s, T o, const T* sh, const Camera<T>& cam,
              const Settings& st, Fwd<T>& f, bool with_sh = true) {
  // Quaternion -> rotation (zero quaternion -> identity).
  const T n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
  f.q_ok = n2 > T(1e-24);
  if (f.q_ok) {
    f.qinv = T(1) / std::sqrt(n2);
    for (int i = 0; i < 4; ++i) f.qn[i] = q[i] * f.qinv;
  } else {
    f.qinv = T(0);
    f.qn[0] = T(1);
    f.qn[1] = f.qn[2] = f.qn[3] = T(0);
  }
  const T w = f.qn[0], x = f.qn[1], y = f.qn[2], z = f.qn[3];
  T(&Rq)[3][3] = f.Rq;
  Rq[0][0] = 1 - 2 * (y * y + z * z); Rq[0][1] = 2 * (x * y - w * z); Rq[0][2] = 2 * (x * z + w * y);
  Rq[1][0] = 2 * (x * y + w * z); Rq[1][1] = 1 - 2 * (x * x + z * z); Rq[1][2] = 2 * (y * z - w * x);
  Rq[2][0] = 2 * (x * z - w * y); Rq[2][1] = 2 * (y * z + w * x); Rq[2][2] = 1 - 2 * (x * x + y * y);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) f.M[i][j] = Rq[i][j] * s[j];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      f.Sig[i][j] = f.M[i][0] * f.M[j][0] + f.M[i][1] * f.M[j][1] + f.M[i][2] * f.M[j][2];
  // Camera frame: t = R mu + T, SigC = R Sig R^T.
  for (int i = 0; i < 3; ++i)
    f.tc[i] = cam.R[i][0] * mu[0] + cam.R[i][1] * mu[1] + cam.R[i][2] * mu[2] + cam.t[i];
  T RS[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      RS[i][j] = cam.R[i][0] * f.Sig[0][j] + cam.R[i][1] * f.Sig[1][j] + cam.R[i][2] * f.Sig[2][j];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      f.SigC[i][j] = RS[i][0] * cam.R[j][0] + RS[i][1] * cam.R[j][1] + RS[i][2] * cam.R[j][2];
  const T tz = f.tc[2];
  const bool in_depth = (tz >= T(st.near_)) & (tz <= T(st.far_));
  f.tz = in_depth ? tz : T(1);
  const T rx = f.tc[0] / f.tz, ry = f.tc[1] / f.tz;
  f.xz = Clamp(rx, cam.lox, cam.hix, f.clamp_x);
  f.yz = Clamp(ry, cam.loy, cam.hiy, f.clamp_y);
  f.J[0][0] = cam.fx / f.tz; f.J[0][1] = T(0); f.J[0][2] = -cam.fx * f.xz / f.tz;
  f.J[1][0] = T(0); f.J[1][1] = cam.fy / f.tz; f.J[1][2] = -cam.fy * f.yz / f.tz;
  T JS[2][3];
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j)
      JS[i][j] = f.J[i][0] * f.SigC[0][j] + f.J[i][1] * f.SigC[1][j] + f.J[i][2] * f.SigC[2][j];
  T C2[2][2];
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 2; ++j)
      C2[i][j] = JS[i][0] * f.J[j][0] + JS[i][1] * f.J[j][1] + JS[i][2] * f.J[j][2];
  f.sxx0 = C2[0][0];
  f.syy0 = C2[1][1];
  f.sxy = T(0.5) * (C2[0][1] + C2[1][0]);
  f.det_raw = f.sxx0 * f.syy0 - f.sxy * f.sxy;
  f.sxx = f.sxx0 + T(st.eps2d);
  f.syy = f.syy0 + T(st.eps2d);
  f.det = f.sxx * f.syy - f.sxy * f.sxy;
  bool valid = in_depth & (f.det > T(0));
  const T det_s = valid ? f.det : T(1);
  f.conic[0] = f.syy / det_s;
  f.conic[1] = -f.sxy / det_s;
  f.conic[2] = f.sxx / det_s;
  f.m2[0] = cam.fx * f.tc[0] / f.tz + cam.cx;
  f.m2[1] = cam.fy * f.tc[1] / f.tz + cam.cy;
  f.opac = o;
  f.rho = T(1);
  f.ratio = T(1);
  f.ratio_free = false;
  if (st.antialiased) {
    f.ratio = valid ? f.det_raw / det_s : T(1);
    const T floor2 = T(kMinComp * kMinComp);
    f.ratio_free = f.ratio > floor2;
    f.rho = std::sqrt(std::max(f.ratio, floor2));
    f.opac = o * f.rho;
  }
  valid = valid & (f.opac >= T(kAlphaMin));
  f.valid = valid;
  // SH colour (not masked by validity, as in the XLA twin).
  T d[3];
  for (int i = 0; i < 3; ++i) d[i] = mu[i] - cam.center[i];
  const T dn2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
  f.d_ok = dn2 > T(1e-30);
  if (f.d_ok) {
    f.dnorm_inv = T(1) / std::sqrt(dn2);
    for (int i = 0; i < 3; ++i) f.dir[i] = d[i] * f.dnorm_inv;
  } else {
    f.dnorm_inv = T(0);
    f.dir[0] = f.dir[1] = T(0);
    f.dir[2] = T(1);
  }
  if (!with_sh) return;
  T basis[25];
  ShBasis<T>(f.dir[0], f.dir[1], f.dir[2], static_cast<int>(st.degree), basis);
  const int kd = static_cast<int>((st.degree + 1) * (st.degree + 1));
  T acc[3] = {T(0), T(0), T(0)};
  for (int kk = 0; kk < kd; ++kk)
    for (int ch = 0; ch < 3; ++ch) acc[ch] += basis[kk] * sh[kk * 3 + ch];
  for (int ch = 0; ch < 3; ++ch) f.rgb_raw[ch] = acc[ch] + T(0.5);
}

// Screen box / tile rectangle (non-differentiable) and the record; returns validity.
template <typename T>
void Emit(const Fwd<T>& f, const Settings& st, T* rec, int32_t* rect) {
  bool valid = f.valid;
  T rx = 0, ry = 0;
  if (valid) {
    const T log_term = std::log(std::max(f.opac, T(kAlphaMin)) / T(kAlphaMin));
    const T extend = std::min(T(kExtend), std::sqrt(T(2) * log_term)) * T(1.0001) + T(1e-4);
    const T big = T(1e7);
    rx = std::ceil(std::min(extend * std::sqrt(std::max(f.sxx, T(0))), big));
    ry = std::ceil(std::min(extend * std::sqrt(std::max(f.syy, T(0))), big));
    const bool on_screen = (f.m2[0] + rx > T(0)) & (f.m2[0] - rx < T(st.width)) &
                           (f.m2[1] + ry > T(0)) & (f.m2[1] - ry < T(st.height));
    valid = on_screen & std::isfinite(f.m2[0]) & std::isfinite(f.m2[1]);
  }
  if (!valid) {
    for (int i = 0; i < kRec; ++i) rec[i] = T(0);
    for (int ch = 0; ch < 3; ++ch) rec[6 + ch] = std::max(f.rgb_raw[ch], T(0));
    rect[0] = rect[1] = rect[2] = rect[3] = 0;
    return;
  }
  rec[0] = f.m2[0];
  rec[1] = f.m2[1];
  rec[2] = f.conic[0];
  rec[3] = f.conic[1];
  rec[4] = f.conic[2];
  rec[5] = f.opac;
  for (int ch = 0; ch < 3; ++ch) rec[6 + ch] = std::max(f.rgb_raw[ch], T(0));
  rec[9] = f.tc[2];
  // Pixel-window helpers for the compositor (same widening as the screen box above).
  const T l2 = T(2) * std::log(f.opac / T(kAlphaMin)) * T(1.0001) + T(1e-4);
  const T cdet = f.conic[0] * f.conic[2] - f.conic[1] * f.conic[1];
  rec[10] = l2;
  rec[11] = cdet > T(0) ? std::sqrt(l2 * f.conic[0] / cdet) + T(1) : T(1e30);
  // Tile rectangle exactly as tiles.tile_rects (radii are > 0 here).
  const T ts = T(kTileSide);
  auto clip = [](T v, int64_t hi) {
    return static_cast<int32_t>(std::min(std::max(v, T(0)), T(hi)));
  };
  rect[0] = clip(std::floor((f.m2[0] - rx) / ts), st.grid_w);
  rect[1] = clip(std::ceil((f.m2[0] + rx) / ts), st.grid_w);
  rect[2] = clip(std::floor((f.m2[1] - ry) / ts), st.grid_h);
  rect[3] = clip(std::ceil((f.m2[1] + ry) / ts), st.grid_h);
}

// What both handlers read first (LoadScene): sizes, settings, the Gaussians' inputs and the
// cameras.
template <typename T>
struct Scene {
  int64_t n, ncam;
  Settings st;
  const T *mu, *q, *s, *o, *sh;
  std::vector<Camera<T>> cams;

  // Forward1 of (camera c, Gaussian g).
  void Forward(int64_t c, int64_t g, Fwd<T>& f, bool with_sh = true) const {
    Forward1<T>(mu + 3 * g, q + 4 * g, s + 3 * g, o[g], sh + g * st.ncoef * 3, cams[c], st, f,
                with_sh);
  }
};

template <typename T, ffi::DataType DT>
ffi::Error LoadScene(const ffi::Buffer<DT>& means, const ffi::Buffer<DT>& quats,
                     const ffi::Buffer<DT>& scales, const ffi::Buffer<DT>& opac,
                     const ffi::Buffer<DT>& sh, const ffi::Buffer<DT>& viewmats,
                     const ffi::Buffer<DT>& ks, int64_t width, int64_t height, int64_t grid_w,
                     int64_t grid_h, int64_t degree, double near_, double far_, double eps2d,
                     int64_t antialiased, Scene<T>& sc) {
  sc.n = means.dimensions()[0];
  sc.ncam = viewmats.dimensions()[0];
  const int64_t ncoef = sh.dimensions()[1];
  if (degree < 0 || (degree + 1) * (degree + 1) > ncoef || degree > 4)
    return ffi::Error::InvalidArgument("bad sh degree");
  sc.st = Settings{width, height, grid_w, grid_h, degree, ncoef, near_, far_, eps2d,
                   antialiased != 0};
  sc.mu = means.typed_data();
  sc.q = quats.typed_data();
  sc.s = scales.typed_data();
  sc.o = opac.typed_data();
  sc.sh = sh.typed_data();
  for (int64_t c = 0; c < sc.ncam; ++c)
    sc.cams.push_back(LoadCamera<T>(viewmats.typed_data() + 16 * c, ks.typed_data() + 9 * c,
                                    width, height));
  return ffi::Error::Success();
}

template <typename T, ffi::DataType DT>
ffi::Error ProjectFwd(ffi::Buffer<DT> means, ffi::Buffer<DT> quats, ffi::Buffer<DT> scales,
                      ffi::Buffer<DT> opac, ffi::Buffer<DT> sh, ffi::Buffer<DT> viewmats,
                      ffi::Buffer<DT> ks, ffi::ResultBuffer<DT> rec_out,
                      ffi::ResultBuffer<ffi::S32> rect_out, int64_t width, int64_t height,
                      int64_t grid_w, int64_t grid_h, int64_t degree, double near_,
                      double far_, double eps2d, int64_t antialiased) {
  Scene<T> sc;
  const ffi::Error err = LoadScene<T, DT>(means, quats, scales, opac, sh, viewmats, ks, width,
                                          height, grid_w, grid_h, degree, near_, far_, eps2d,
                                          antialiased, sc);
  if (err.failure()) return err;
  const int64_t n = sc.n;
  T* rec = rec_out->typed_data();
  int32_t* rect = rect_out->typed_data();
  const int64_t nb = (n + kBlock - 1) / kBlock;
  ParallelBlocks(nb, [&](int64_t b) {
    const int64_t lo = b * kBlock, hi = std::min(n, lo + kBlock);
    Fwd<T> f;
    for (int64_t c = 0; c < sc.ncam; ++c)
      for (int64_t g = lo; g < hi; ++g) {
        sc.Forward(c, g, f);
        Emit<T>(f, sc.st, rec + (c * n + g) * kRec, rect + (c * n + g) * 4);
      }
  });
  return ffi::Error::Success();
}

// ---------------------------------------------------------------------------------------
// Hand VJP of Forward1 + Emit, one function per forward stage, applied in reverse order by
// Backward1. Each stage adds into the gradients it is given, in the order the single-function
// version did (the floating-point sums, and so the outputs, are unchanged by the split).
// Camera partials: dR [3][3] and dT [3] as doubles, dK = (fx, fy, cx, cy).

// The stages are forced inline so that the compiler optimises Backward1 as one function, as
// it did before the split: GCC contracts a * b + c into FMAs (its C++ default) depending on
// the surrounding code, and inlining keeps the float32 results bit-identical to the unsplit
// version (float64 ones differ by an ulp at most in d quats / d scales).
#define ARTSPLAT_STAGE __attribute__((always_inline)) inline

// Partials of the projection stages that flow back towards the camera-frame mean and K.
template <typename T>
struct ScreenGrad {
  T dt[3];                   // d camera-frame mean t
  T dfx, dfy, dcx, dcy;      // d intrinsics
  T G2[2][2];                // d undilated 2D covariance (symmetric)
};

// SH colour (always live, like the XLA twin): rgb = max(sum_k basis_k(dir) sh_k + 0.5, 0) with
// dir = (mu - center) / |mu - center|, center = -R^T t.
template <typename T>
ARTSPLAT_STAGE void ShColorVjp(const T* sh, const Camera<T>& cam, const Settings& st,
                               const Fwd<T>& f, const T* dr, T* dmu, T* dsh, double* dR,
                               double* dT) {
  T drgb[3];
  for (int ch = 0; ch < 3; ++ch) drgb[ch] = f.rgb_raw[ch] > T(0) ? dr[6 + ch] : T(0);
  if (drgb[0] == T(0) && drgb[1] == T(0) && drgb[2] == T(0)) return;
  const int kd = static_cast<int>((st.degree + 1) * (st.degree + 1));
  Dual dx{double(f.dir[0]), 1, 0, 0}, dy{double(f.dir[1]), 0, 1, 0},
      dz{double(f.dir[2]), 0, 0, 1};
  Dual basis[25];
  ShBasis<Dual>(dx, dy, dz, static_cast<int>(st.degree), basis);
  double gd[3] = {0, 0, 0};
  for (int kk = 0; kk < kd; ++kk) {
    double wk = 0;
    for (int ch = 0; ch < 3; ++ch) {
      dsh[kk * 3 + ch] += static_cast<T>(basis[kk].v) * drgb[ch];
      wk += double(sh[kk * 3 + ch]) * double(drgb[ch]);
    }
    gd[0] += wk * basis[kk].dx;
    gd[1] += wk * basis[kk].dy;
    gd[2] += wk * basis[kk].dz;
  }
  if (!f.d_ok) return;
  // dir = d / |d|: dd = (g - dir (dir . g)) / |d|
  const double dot = gd[0] * f.dir[0] + gd[1] * f.dir[1] + gd[2] * f.dir[2];
  double dd[3];
  for (int i = 0; i < 3; ++i) {
    dd[i] = (gd[i] - double(f.dir[i]) * dot) * double(f.dnorm_inv);
    dmu[i] += static_cast<T>(dd[i]);
  }
  // d = mu - center, center = -R^T t: dcenter = -dd; dT = R dd; dR[j][i] += t_j dd_i.
  for (int j = 0; j < 3; ++j) {
    dT[j] += double(cam.R[j][0]) * dd[0] + double(cam.R[j][1]) * dd[1] +
             double(cam.R[j][2]) * dd[2];
    for (int i = 0; i < 3; ++i) dR[3 * j + i] += double(cam.t[j]) * dd[i];
  }
}

// Record outputs -> the 2D stage: means2d = (fx tx / tz + cx, fy ty / tz + cy), depth = tz,
// conic = inverse of the dilated 2D covariance, opacity (x the antialiasing compensation rho).
template <typename T>
ARTSPLAT_STAGE ScreenGrad<T> ScreenVjp(T o, const Camera<T>& cam, const Settings& st,
                                       const Fwd<T>& f, const T* dr, T* dop) {
  const T fx = cam.fx, fy = cam.fy, tz = f.tz;
  const T du = dr[0], dv = dr[1], dA = dr[2], dB = dr[3], dC = dr[4], dO = dr[5];
  ScreenGrad<T> g;
  g.dt[0] = 0;
  g.dt[1] = 0;
  g.dt[2] = dr[9];   // depth output = camera z
  g.dfx = 0;
  g.dfy = 0;
  g.dcx = du;
  g.dcy = dv;
  g.dfx += du * f.tc[0] / tz;
  g.dfy += dv * f.tc[1] / tz;
  g.dt[0] += du * fx / tz;
  g.dt[1] += dv * fy / tz;
  g.dt[2] += -(du * fx * f.tc[0] + dv * fy * f.tc[1]) / (tz * tz);
  // conic = inverse of the dilated covariance: dSigma2 = -Q G Q.
  const T A = f.conic[0], B = f.conic[1], Cc = f.conic[2];
  T dsxx = -(A * A * dA + A * B * dB + B * B * dC);
  T dsxy = -(T(2) * A * B * dA + (A * Cc + B * B) * dB + T(2) * B * Cc * dC);
  T dsyy = -(B * B * dA + B * Cc * dB + Cc * Cc * dC);
  T dsxx0 = 0, dsyy0 = 0;
  if (st.antialiased) {
    // opacity = o rho, rho = sqrt(max(det_raw / det, floor^2)).
    *dop += dO * f.rho;
    if (f.ratio_free) {
      const T dratio = dO * o * T(0.5) / f.rho;
      const T ddet_raw = dratio / f.det;
      const T ddet = -dratio * f.det_raw / (f.det * f.det);
      dsxx0 += ddet_raw * f.syy0;
      dsyy0 += ddet_raw * f.sxx0;
      dsxy += -T(2) * f.sxy * ddet_raw;
      dsxx += ddet * f.syy;
      dsyy += ddet * f.sxx;
      dsxy += -T(2) * f.sxy * ddet;
    }
  } else {
    *dop += dO;
  }
  // The eps2d dilation is a constant shift: the dilated and undilated gradients add.
  dsxx0 += dsxx;
  dsyy0 += dsyy;
  g.G2[0][0] = dsxx0;
  g.G2[0][1] = T(0.5) * dsxy;
  g.G2[1][0] = T(0.5) * dsxy;
  g.G2[1][1] = dsyy0;
  return g;
}

// cov2 = J SigC J^T: dJ = G2 J SigC^T + G2^T J SigC, dSigC = J^T G2 J.
template <typename T>
ARTSPLAT_STAGE void Cov2dVjp(const Fwd<T>& f, const T (&G2)[2][2], T (&dJ)[2][3], T (&dSC)[3][3]) {
  T JS[2][3], JSt[2][3];
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j) {
      JS[i][j] = f.J[i][0] * f.SigC[0][j] + f.J[i][1] * f.SigC[1][j] + f.J[i][2] * f.SigC[2][j];
      JSt[i][j] = f.J[i][0] * f.SigC[j][0] + f.J[i][1] * f.SigC[j][1] + f.J[i][2] * f.SigC[j][2];
    }
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j)
      dJ[i][j] = G2[i][0] * JSt[0][j] + G2[i][1] * JSt[1][j] + G2[0][i] * JS[0][j] +
                 G2[1][i] * JS[1][j];
  T GJ[2][3];
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 3; ++j) GJ[i][j] = G2[i][0] * f.J[0][j] + G2[i][1] * f.J[1][j];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) dSC[i][j] = f.J[0][i] * GJ[0][j] + f.J[1][i] * GJ[1][j];
}

// The clamp helper: v = clip(t_a / tz, lo, hi) on one image axis (x: t_a = tx, focal fx,
// centre cx, extent W; y likewise). Like jnp.clip, the gradient goes to the input when the
// clip is free and to the active bound otherwise; the bounds depend on K through
// lo = -(c + m E / 2) / f and hi = ((1 + m / 2) E - c) / f (m = kClampMargin, LoadCamera).
template <typename T>
inline void ClampVjp(int side, T dv, T t_a, T tz, T focal, T centre, T extent, T& dt_a,
                     T& dt_z, T& d_centre, T& d_focal) {
  if (side == 0) {
    dt_a += dv / tz;
    dt_z += -dv * t_a / (tz * tz);
  } else if (side < 0) {
    d_centre += -dv / focal;
    d_focal += dv * (centre + T(0.5 * kClampMargin) * extent) / (focal * focal);
  } else {
    d_centre += -dv / focal;
    d_focal += -dv * (T(1 + 0.5 * kClampMargin) * extent - centre) / (focal * focal);
  }
}

// J = [[fx/tz, 0, -fx xz/tz], [0, fy/tz, -fy yz/tz]] with (xz, yz) the clamped directions.
template <typename T>
ARTSPLAT_STAGE void JacobianVjp(const Camera<T>& cam, const Settings& st, const Fwd<T>& f,
                                const T (&dJ)[2][3], ScreenGrad<T>& g) {
  const T fx = cam.fx, fy = cam.fy, tz = f.tz;
  g.dfx += dJ[0][0] / tz - dJ[0][2] * f.xz / tz;
  g.dfy += dJ[1][1] / tz - dJ[1][2] * f.yz / tz;
  g.dt[2] += (-dJ[0][0] * fx + dJ[0][2] * fx * f.xz - dJ[1][1] * fy + dJ[1][2] * fy * f.yz) /
             (tz * tz);
  const T dxz = -dJ[0][2] * fx / tz, dyz = -dJ[1][2] * fy / tz;
  ClampVjp<T>(f.clamp_x, dxz, f.tc[0], tz, fx, cam.cx, T(st.width), g.dt[0], g.dt[2], g.dcx,
              g.dfx);
  ClampVjp<T>(f.clamp_y, dyz, f.tc[1], tz, fy, cam.cy, T(st.height), g.dt[1], g.dt[2], g.dcy,
              g.dfy);
}

// SigC = R Sig R^T: dSig = R^T dSC R, dR += dSC R Sig^T + dSC^T R Sig; then t = R mu + T.
template <typename T>
ARTSPLAT_STAGE void CameraFrameVjp(const T* mu, const Camera<T>& cam, const Fwd<T>& f,
                                   const T (&dSC)[3][3], const T (&dt)[3], T (&dSig)[3][3],
                                   T* dmu, double* dR, double* dT) {
  T RS[3][3];   // R Sig (Sig symmetric)
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      RS[i][j] = cam.R[i][0] * f.Sig[0][j] + cam.R[i][1] * f.Sig[1][j] + cam.R[i][2] * f.Sig[2][j];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double acc = 0;
      for (int k = 0; k < 3; ++k)
        acc += double(dSC[i][k] + dSC[k][i]) * double(RS[k][j]);
      dR[3 * i + j] += acc;
    }
  T tmp[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      tmp[i][j] = dSC[i][0] * cam.R[0][j] + dSC[i][1] * cam.R[1][j] + dSC[i][2] * cam.R[2][j];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      dSig[i][j] = cam.R[0][i] * tmp[0][j] + cam.R[1][i] * tmp[1][j] + cam.R[2][i] * tmp[2][j];
  for (int i = 0; i < 3; ++i) {
    dmu[i] += cam.R[0][i] * dt[0] + cam.R[1][i] * dt[1] + cam.R[2][i] * dt[2];
    dT[i] += dt[i];
    for (int j = 0; j < 3; ++j) dR[3 * i + j] += double(dt[i]) * double(mu[j]);
  }
}

// Sig = M M^T with M = Rq diag(s): dM = (dSig + dSig^T) M; ds_j = sum_i dM_ij Rq_ij, and
// G = dRq = dM diag(s) for the quaternion stage.
template <typename T>
ARTSPLAT_STAGE void Cov3dVjp(const T* s, const Fwd<T>& f, const T (&dSig)[3][3], T* ds,
                             T (&G)[3][3]) {
  T dM[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      T acc = 0;
      for (int k = 0; k < 3; ++k) acc += (dSig[i][k] + dSig[k][i]) * f.M[k][j];
      dM[i][j] = acc;
    }
  for (int j = 0; j < 3; ++j) {
    T acc = 0;
    for (int i = 0; i < 3; ++i) {
      acc += dM[i][j] * f.Rq[i][j];
      G[i][j] = dM[i][j] * s[j];
    }
    ds[j] += acc;
  }
}

// Rq = rotation of qn = q / |q| (w, x, y, z); no gradient for a replaced zero quaternion.
template <typename T>
ARTSPLAT_STAGE void QuatVjp(const Fwd<T>& f, const T (&G)[3][3], T* dq) {
  if (!f.q_ok) return;
  const T w = f.qn[0], x = f.qn[1], y = f.qn[2], z = f.qn[3];
  T dn[4];
  dn[0] = 2 * (-z * G[0][1] + y * G[0][2] + z * G[1][0] - x * G[1][2] - y * G[2][0] + x * G[2][1]);
  dn[1] = 2 * (y * G[0][1] + z * G[0][2] + y * G[1][0] - 2 * x * G[1][1] - w * G[1][2] +
               z * G[2][0] + w * G[2][1] - 2 * x * G[2][2]);
  dn[2] = 2 * (-2 * y * G[0][0] + x * G[0][1] + w * G[0][2] + x * G[1][0] + z * G[1][2] -
               w * G[2][0] + z * G[2][1] - 2 * y * G[2][2]);
  dn[3] = 2 * (-2 * z * G[0][0] - w * G[0][1] + x * G[0][2] + w * G[1][0] - 2 * z * G[1][1] +
               y * G[1][2] + x * G[2][0] + y * G[2][1]);
  const T dot = dn[0] * f.qn[0] + dn[1] * f.qn[1] + dn[2] * f.qn[2] + dn[3] * f.qn[3];
  for (int i = 0; i < 4; ++i) dq[i] += (dn[i] - f.qn[i] * dot) * f.qinv;
}

// VJP of Forward1 + Emit for one (camera, Gaussian). dr = d_rec[0..9] (columns 10, 11 are not
// differentiable). Accumulates into the per-Gaussian gradients and the camera partials
// dR [3][3], dT [3], dK (fx, fy, cx, cy). Culled instances get only the colour gradient.
template <typename T>
void Backward1(const T* mu, const T* s, T o, const T* sh, const Camera<T>& cam,
               const Settings& st, const Fwd<T>& f, bool valid, const T* dr, T* dmu, T* dq,
               T* ds, T* dop, T* dsh, double* dR, double* dT, double* dK) {
  ShColorVjp<T>(sh, cam, st, f, dr, dmu, dsh, dR, dT);
  if (!valid) return;
  ScreenGrad<T> g = ScreenVjp<T>(o, cam, st, f, dr, dop);
  T dJ[2][3], dSC[3][3];
  Cov2dVjp<T>(f, g.G2, dJ, dSC);
  JacobianVjp<T>(cam, st, f, dJ, g);
  dK[0] += g.dfx; dK[1] += g.dfy; dK[2] += g.dcx; dK[3] += g.dcy;
  T dSig[3][3];
  CameraFrameVjp<T>(mu, cam, f, dSC, g.dt, dSig, dmu, dR, dT);
  T G[3][3];
  Cov3dVjp<T>(s, f, dSig, ds, G);
  QuatVjp<T>(f, G, dq);
}

template <typename T, ffi::DataType DT>
ffi::Error ProjectBwd(ffi::Buffer<DT> means, ffi::Buffer<DT> quats, ffi::Buffer<DT> scales,
                      ffi::Buffer<DT> opac, ffi::Buffer<DT> sh, ffi::Buffer<DT> viewmats,
                      ffi::Buffer<DT> ks, ffi::Buffer<DT> recs, ffi::Buffer<DT> d_rec,
                      ffi::ResultBuffer<DT> d_means,
                      ffi::ResultBuffer<DT> d_quats, ffi::ResultBuffer<DT> d_scales,
                      ffi::ResultBuffer<DT> d_opac, ffi::ResultBuffer<DT> d_sh,
                      ffi::ResultBuffer<DT> d_viewmats, ffi::ResultBuffer<DT> d_ks,
                      int64_t width, int64_t height, int64_t grid_w, int64_t grid_h,
                      int64_t degree, double near_, double far_, double eps2d,
                      int64_t antialiased) {
  Scene<T> sc;
  const ffi::Error err = LoadScene<T, DT>(means, quats, scales, opac, sh, viewmats, ks, width,
                                          height, grid_w, grid_h, degree, near_, far_, eps2d,
                                          antialiased, sc);
  if (err.failure()) return err;
  const int64_t n = sc.n, ncam = sc.ncam, ncoef = sc.st.ncoef;
  const T* dr = d_rec.typed_data();
  const T* rc = recs.typed_data();
  T* dmu = d_means->typed_data();
  T* dq = d_quats->typed_data();
  T* ds = d_scales->typed_data();
  T* dop = d_opac->typed_data();
  T* dsh = d_sh->typed_data();
  const int64_t nb = (n + kBlock - 1) / kBlock;
  // Camera partials per block: 12 (R, t) + 4 (fx, fy, cx, cy) doubles per camera.
  std::vector<double> part(static_cast<size_t>(nb * ncam * 16), 0.0);
  ParallelBlocks(nb, [&](int64_t b) {
    const int64_t lo = b * kBlock, hi = std::min(n, lo + kBlock);
    std::fill(dmu + 3 * lo, dmu + 3 * hi, T(0));
    std::fill(dq + 4 * lo, dq + 4 * hi, T(0));
    std::fill(ds + 3 * lo, ds + 3 * hi, T(0));
    std::fill(dop + lo, dop + hi, T(0));
    std::fill(dsh + lo * ncoef * 3, dsh + hi * ncoef * 3, T(0));
    Fwd<T> f;
    for (int64_t c = 0; c < ncam; ++c) {
      double* pc = part.data() + (b * ncam + c) * 16;
      for (int64_t g = lo; g < hi; ++g) {
        const T* drg = dr + (c * n + g) * kRec;
        bool any = false;
        for (int i = 0; i < 10; ++i) any |= drg[i] != T(0);
        if (!any) continue;
        sc.Forward(c, g, f, /*with_sh=*/false);
        // From the forward's record: culled instances have opacity 0 (valid ones >= 1/255);
        // colour > 0 <=> the SH sum + 0.5 was above the clamp.
        const T* rcg = rc + (c * n + g) * kRec;
        const bool valid = rcg[5] != T(0);
        for (int ch = 0; ch < 3; ++ch) f.rgb_raw[ch] = rcg[6 + ch];
        Backward1<T>(sc.mu + 3 * g, sc.s + 3 * g, sc.o[g], sc.sh + g * ncoef * 3,
                     sc.cams[c], sc.st, f, valid, drg, dmu + 3 * g, dq + 4 * g, ds + 3 * g,
                     dop + g, dsh + g * ncoef * 3, pc, pc + 9, pc + 12);
      }
    }
  });
  T* dvm = d_viewmats->typed_data();
  T* dk = d_ks->typed_data();
  std::fill(dvm, dvm + 16 * ncam, T(0));
  std::fill(dk, dk + 9 * ncam, T(0));
  for (int64_t c = 0; c < ncam; ++c) {
    double acc[16] = {0};
    for (int64_t b = 0; b < nb; ++b)
      for (int i = 0; i < 16; ++i) acc[i] += part[(b * ncam + c) * 16 + i];
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) dvm[16 * c + 4 * i + j] = static_cast<T>(acc[3 * i + j]);
      dvm[16 * c + 4 * i + 3] = static_cast<T>(acc[9 + i]);
    }
    dk[9 * c + 0] = static_cast<T>(acc[12]);
    dk[9 * c + 4] = static_cast<T>(acc[13]);
    dk[9 * c + 2] = static_cast<T>(acc[14]);
    dk[9 * c + 5] = static_cast<T>(acc[15]);
  }
  return ffi::Error::Success();
}

}  // namespace

#define ARTSPLAT_PROJ_ATTRS                                                               \
  .Attr<int64_t>("width").Attr<int64_t>("height").Attr<int64_t>("grid_w")                 \
      .Attr<int64_t>("grid_h").Attr<int64_t>("degree").Attr<double>("near")               \
      .Attr<double>("far").Attr<double>("eps2d").Attr<int64_t>("antialiased")

#define ARTSPLAT_BIND_PROJ_FWD(DT)                                                        \
  ffi::Ffi::Bind()                                                                        \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()               \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()               \
      .Arg<ffi::Buffer<DT>>()                                                             \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<ffi::S32>>() ARTSPLAT_PROJ_ATTRS

#define ARTSPLAT_BIND_PROJ_BWD(DT)                                                        \
  ffi::Ffi::Bind()                                                                        \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()               \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()               \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()               \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()               \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()               \
      .Ret<ffi::Buffer<DT>>() ARTSPLAT_PROJ_ATTRS

XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatProjectFwdF32, (ProjectFwd<float, ffi::F32>),
                              ARTSPLAT_BIND_PROJ_FWD(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatProjectFwdF64, (ProjectFwd<double, ffi::F64>),
                              ARTSPLAT_BIND_PROJ_FWD(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatProjectBwdF32, (ProjectBwd<float, ffi::F32>),
                              ARTSPLAT_BIND_PROJ_BWD(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatProjectBwdF64, (ProjectBwd<double, ffi::F64>),
                              ARTSPLAT_BIND_PROJ_BWD(ffi::F64));
