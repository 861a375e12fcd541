// Native CPU softmax attention forward (XLA FFI custom call), the fast twin of
// model/attention.py's blockwise forward: same function, same outputs (o, scaled row max, row
// sum), so its custom VJP can reuse the XLA blockwise backward, which recomputes each block's
// probabilities from those two statistics.
//
// Per (group, block of query rows): S = Q Kᵀ over whole key rows into a per-thread buffer
// that stays in L2, the exact row max m, P = exp((S − m)·scale) in place, l = Σ P, then
// O = P V / l. Whole rows (no online rescaling over key blocks) as in the XLA version.
//
// Why native: on XLA:CPU the per-head products of attention run as small batched dots and
// separate reduction passes over the [rows, Tk] logits (2-core AMD EPYC: the 2,088-token
// global attention at ~175 ms against 112 ms of FLOPs at the box's matmul rate, the 8 × 261
// frame attention at ~45 ms against ~14 ms). Here both products are register-blocked 6 × 16
// FMA tiles (AVX2) over cache-resident panels, and max / exp / sum / scale are fused into one
// pass per row.
//
// Layouts (row-major, float32): q [G, Tq, d], k [G, Tk, d], v [G, Tk, dv] ->
// o [G, Tq, dv], ms [G, Tq] (= max_j s_ij · scale), l [G, Tq] (= Σ_j exp(s_ij·scale − ms_i)).
// Work items (group, row block) are split into contiguous ranges, one per thread; every item
// writes only its own rows, so results do not depend on the thread count.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <thread>
#include <vector>

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define ARTSPLAT_ATTN_AVX2 1
#endif

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

constexpr int kRows = 6;        // rows of one register tile
constexpr int kCols = 16;       // columns of one register tile (two 8-float vectors)
constexpr int64_t kKeyChunk = 256;  // keys per P·V panel (a 16-column V panel: 16 KB)
constexpr int64_t kScoreBytes = 256 * 1024;  // per-thread score block (L2)

int HwThreads() {
  int hw = static_cast<int>(std::thread::hardware_concurrency());
  return std::max(1, std::min(hw, 16));
}

template <typename Fn>
void RunThreads(int threads, Fn fn) {
  if (threads <= 1) {
    fn(0);
    return;
  }
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back([=] { fn(t); });
  fn(0);
  for (auto& th : pool) th.join();
}

// s[r][0:16] = Σ_c q[r][c] · kt[c][0:16] for r < R (q rows ldq apart, kt rows ldk apart).
template <int R>
inline void ScoreTile(const float* q, int64_t ldq, const float* kt, int64_t ldk, int64_t d,
                      float* s, int64_t lds) {
#ifdef ARTSPLAT_ATTN_AVX2
  __m256 a0[R], a1[R];
  for (int r = 0; r < R; ++r) a0[r] = a1[r] = _mm256_setzero_ps();
  for (int64_t c = 0; c < d; ++c) {
    const __m256 k0 = _mm256_loadu_ps(kt + c * ldk);
    const __m256 k1 = _mm256_loadu_ps(kt + c * ldk + 8);
    for (int r = 0; r < R; ++r) {
      const __m256 b = _mm256_broadcast_ss(q + r * ldq + c);
      a0[r] = _mm256_fmadd_ps(b, k0, a0[r]);
      a1[r] = _mm256_fmadd_ps(b, k1, a1[r]);
    }
  }
  for (int r = 0; r < R; ++r) {
    _mm256_storeu_ps(s + r * lds, a0[r]);
    _mm256_storeu_ps(s + r * lds + 8, a1[r]);
  }
#else
  float acc[R][kCols] = {};
  for (int64_t c = 0; c < d; ++c)
    for (int r = 0; r < R; ++r)
      for (int j = 0; j < kCols; ++j) acc[r][j] += q[r * ldq + c] * kt[c * ldk + j];
  for (int r = 0; r < R; ++r)
    for (int j = 0; j < kCols; ++j) s[r * lds + j] = acc[r][j];
#endif
}

// o[r][0:W] (+)= Σ_{j<n} p[r][j] · v[j][0:W] for r < R; W = 16 (vector path) or w < 16 (tail).
template <int R>
inline void ValueTile(const float* p, int64_t ldp, const float* v, int64_t ldv, int64_t n,
                      float* o, int64_t ldo, int w, bool accumulate) {
#ifdef ARTSPLAT_ATTN_AVX2
  if (w == kCols) {
    __m256 a0[R], a1[R];
    for (int r = 0; r < R; ++r) {
      a0[r] = accumulate ? _mm256_loadu_ps(o + r * ldo) : _mm256_setzero_ps();
      a1[r] = accumulate ? _mm256_loadu_ps(o + r * ldo + 8) : _mm256_setzero_ps();
    }
    for (int64_t j = 0; j < n; ++j) {
      const __m256 v0 = _mm256_loadu_ps(v + j * ldv);
      const __m256 v1 = _mm256_loadu_ps(v + j * ldv + 8);
      for (int r = 0; r < R; ++r) {
        const __m256 b = _mm256_broadcast_ss(p + r * ldp + j);
        a0[r] = _mm256_fmadd_ps(b, v0, a0[r]);
        a1[r] = _mm256_fmadd_ps(b, v1, a1[r]);
      }
    }
    for (int r = 0; r < R; ++r) {
      _mm256_storeu_ps(o + r * ldo, a0[r]);
      _mm256_storeu_ps(o + r * ldo + 8, a1[r]);
    }
    return;
  }
#endif
  float acc[R][kCols];
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < w; ++c) acc[r][c] = accumulate ? o[r * ldo + c] : 0.0f;
  for (int64_t j = 0; j < n; ++j)
    for (int r = 0; r < R; ++r) {
      const float b = p[r * ldp + j];
      for (int c = 0; c < w; ++c) acc[r][c] += b * v[j * ldv + c];
    }
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < w; ++c) o[r * ldo + c] = acc[r][c];
}

template <template <int> class Tile, typename... Args>
inline void ForRows(int rows, Args... args) {
  switch (rows) {
    case 6: Tile<6>::Run(args...); break;
    case 5: Tile<5>::Run(args...); break;
    case 4: Tile<4>::Run(args...); break;
    case 3: Tile<3>::Run(args...); break;
    case 2: Tile<2>::Run(args...); break;
    default: Tile<1>::Run(args...); break;
  }
}

template <int R>
struct ScoreRun {
  static void Run(const float* q, int64_t ldq, const float* kt, int64_t ldk, int64_t d, float* s,
                  int64_t lds) {
    ScoreTile<R>(q, ldq, kt, ldk, d, s, lds);
  }
};

template <int R>
struct ValueRun {
  static void Run(const float* p, int64_t ldp, const float* v, int64_t ldv, int64_t n, float* o,
                  int64_t ldo, int w, bool accumulate) {
    ValueTile<R>(p, ldp, v, ldv, n, o, ldo, w, accumulate);
  }
};

#ifdef ARTSPLAT_ATTN_AVX2
// exp(x) for x <= 0 (arguments below −87.3 give ~1e-38 instead of a denormal or 0): Cody-Waite
// reduction by ln 2 and a degree-6 polynomial, ~1 ulp on the range used.
inline __m256 ExpNonPositive(__m256 x) {
  x = _mm256_max_ps(x, _mm256_set1_ps(-87.3365f));
  __m256 fx = _mm256_fmadd_ps(x, _mm256_set1_ps(1.44269504088896341f), _mm256_set1_ps(0.5f));
  fx = _mm256_floor_ps(fx);
  x = _mm256_fnmadd_ps(fx, _mm256_set1_ps(0.693359375f), x);
  x = _mm256_fnmadd_ps(fx, _mm256_set1_ps(-2.12194440e-4f), x);
  const __m256 z = _mm256_mul_ps(x, x);
  __m256 y = _mm256_set1_ps(1.9875691500e-4f);
  y = _mm256_fmadd_ps(y, x, _mm256_set1_ps(1.3981999507e-3f));
  y = _mm256_fmadd_ps(y, x, _mm256_set1_ps(8.3334519073e-3f));
  y = _mm256_fmadd_ps(y, x, _mm256_set1_ps(4.1665795894e-2f));
  y = _mm256_fmadd_ps(y, x, _mm256_set1_ps(1.6666665459e-1f));
  y = _mm256_fmadd_ps(y, x, _mm256_set1_ps(5.0000001201e-1f));
  y = _mm256_fmadd_ps(y, z, _mm256_add_ps(x, _mm256_set1_ps(1.0f)));
  __m256i n = _mm256_cvttps_epi32(fx);
  n = _mm256_slli_epi32(_mm256_add_epi32(n, _mm256_set1_epi32(127)), 23);
  return _mm256_mul_ps(y, _mm256_castsi256_ps(n));
}
#endif

// One row of scores s[0:tk] -> exp((s − m)·scale) in place; returns (m·scale, Σ).
inline void SoftmaxRow(float* s, int64_t tk, float scale, float* ms_out, float* l_out) {
  float m = -INFINITY;
  int64_t j = 0;
#ifdef ARTSPLAT_ATTN_AVX2
  __m256 vm = _mm256_set1_ps(-INFINITY);
  for (; j + 8 <= tk; j += 8) vm = _mm256_max_ps(vm, _mm256_loadu_ps(s + j));
  alignas(32) float lanes[8];
  _mm256_store_ps(lanes, vm);
  for (int i = 0; i < 8; ++i) m = std::max(m, lanes[i]);
#endif
  for (; j < tk; ++j) m = std::max(m, s[j]);
  float sum = 0.0f;
  j = 0;
#ifdef ARTSPLAT_ATTN_AVX2
  const __m256 bm = _mm256_set1_ps(m), bs = _mm256_set1_ps(scale);
  __m256 vs = _mm256_setzero_ps();
  for (; j + 8 <= tk; j += 8) {
    const __m256 e = ExpNonPositive(_mm256_mul_ps(_mm256_sub_ps(_mm256_loadu_ps(s + j), bm), bs));
    _mm256_storeu_ps(s + j, e);
    vs = _mm256_add_ps(vs, e);
  }
  _mm256_store_ps(lanes, vs);
  for (int i = 0; i < 8; ++i) sum += lanes[i];
#endif
  for (; j < tk; ++j) {
    const float e = std::exp((s[j] - m) * scale);
    s[j] = e;
    sum += e;
  }
  *ms_out = m * scale;
  *l_out = sum;
}

ffi::Error AttnFwd(ffi::Buffer<ffi::F32> q_buf, ffi::Buffer<ffi::F32> k_buf,
                   ffi::Buffer<ffi::F32> v_buf, ffi::ResultBuffer<ffi::F32> o_buf,
                   ffi::ResultBuffer<ffi::F32> ms_buf, ffi::ResultBuffer<ffi::F32> l_buf,
                   float scale) {
  const auto qd = q_buf.dimensions(), kd = k_buf.dimensions(), vd = v_buf.dimensions();
  if (qd.size() != 3 || kd.size() != 3 || vd.size() != 3)
    return ffi::Error::InvalidArgument("attention_cpu: q, k, v must be [G, T, d]");
  const int64_t G = qd[0], tq = qd[1], d = qd[2], tk = kd[1], dv = vd[2];
  if (kd[0] != G || vd[0] != G || kd[2] != d || vd[1] != tk)
    return ffi::Error::InvalidArgument("attention_cpu: q/k/v shapes disagree");
  if (G == 0 || tq == 0) return ffi::Error::Success();
  if (tk == 0) return ffi::Error::InvalidArgument("attention_cpu: no keys");
  const float* q = q_buf.typed_data();
  const float* k = k_buf.typed_data();
  const float* v = v_buf.typed_data();
  float* o = o_buf->typed_data();
  float* ms = ms_buf->typed_data();
  float* l = l_buf->typed_data();

  const int64_t tk_pad = (tk + kCols - 1) / kCols * kCols;  // zero-padded key columns
  int64_t bq = kScoreBytes / (4 * tk_pad);
  bq = std::max<int64_t>(kRows, std::min<int64_t>(bq / kRows * kRows, 96));
  bq = std::min(bq, tq);
  const int64_t nblocks = (tq + bq - 1) / bq;
  const int64_t items = G * nblocks;
  const int threads = static_cast<int>(std::min<int64_t>(HwThreads(), items));

  RunThreads(threads, [&](int tid) {
    const int64_t begin = items * tid / threads, end = items * (tid + 1) / threads;
    std::vector<float> kt(static_cast<size_t>(d * tk_pad));  // Kᵀ of the current group
    std::vector<float> s(static_cast<size_t>(bq * tk_pad));
    int64_t packed = -1;
    for (int64_t it = begin; it < end; ++it) {
      const int64_t g = it / nblocks, r0 = (it % nblocks) * bq;
      const int64_t rows = std::min(bq, tq - r0);
      if (packed != g) {
        const float* kg = k + g * tk * d;
        for (int64_t c = 0; c < d; ++c) {
          float* dst = kt.data() + c * tk_pad;
          for (int64_t j = 0; j < tk; ++j) dst[j] = kg[j * d + c];
          for (int64_t j = tk; j < tk_pad; ++j) dst[j] = 0.0f;
        }
        packed = g;
      }
      const float* qb = q + (g * tq + r0) * d;
      // S = Q Kᵀ, one 16-key column panel at a time (its d × 16 slice of Kᵀ stays in L1).
      for (int64_t j0 = 0; j0 < tk_pad; j0 += kCols)
        for (int64_t r = 0; r < rows; r += kRows)
          ForRows<ScoreRun>(static_cast<int>(std::min<int64_t>(kRows, rows - r)), qb + r * d, d,
                            kt.data() + j0, tk_pad, d, s.data() + r * tk_pad + j0, tk_pad);
      float* msb = ms + g * tq + r0;
      float* lb = l + g * tq + r0;
      for (int64_t r = 0; r < rows; ++r)
        SoftmaxRow(s.data() + r * tk_pad, tk, scale, msb + r, lb + r);
      // O = P V over key chunks (a chunk × 16 panel of V stays in L1), then / l.
      const float* vg = v + g * tk * dv;
      float* ob = o + (g * tq + r0) * dv;
      for (int64_t j0 = 0; j0 < tk; j0 += kKeyChunk) {
        const int64_t n = std::min(kKeyChunk, tk - j0);
        for (int64_t c0 = 0; c0 < dv; c0 += kCols) {
          const int w = static_cast<int>(std::min<int64_t>(kCols, dv - c0));
          for (int64_t r = 0; r < rows; r += kRows)
            ForRows<ValueRun>(static_cast<int>(std::min<int64_t>(kRows, rows - r)),
                              s.data() + r * tk_pad + j0, tk_pad, vg + j0 * dv + c0, dv, n,
                              ob + r * dv + c0, dv, w, j0 > 0);
        }
      }
      for (int64_t r = 0; r < rows; ++r) {
        const float inv = 1.0f / lb[r];
        float* orow = ob + r * dv;
        for (int64_t c = 0; c < dv; ++c) orow[c] *= inv;
      }
    }
  });
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(ArtsplatAttnFwdF32, AttnFwd,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Arg<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Ret<ffi::Buffer<ffi::F32>>()
                                  .Attr<float>("scale"));
