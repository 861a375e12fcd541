"""The blockwise attention against its reference twin (values, gradients, masks, dtypes, odd
token counts, block choice) and the one-place implementation selection with its fallbacks."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artsplat_jax.model import attention as A


def _rel(a, b):
  a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
  return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-30))


def _qkv(rng, B, h, tq, tk, d, dtype=np.float32):
  q = rng.normal(size=(B, h, tq, d)).astype(np.float32)
  k = rng.normal(size=(B, h, tk, d)).astype(np.float32)
  v = rng.normal(size=(B, h, tk, d)).astype(np.float32)
  return tuple(jnp.asarray(x, dtype) for x in (q, k, v))


def _mask(rng, shape, tq):
  m = rng.random(shape) > 0.4
  if shape[-2] == tq:
    m[(0,) * (len(shape) - 2) + (3,)] = False  # a fully masked row: uniform in the reference
  return jnp.asarray(m)


# (B, h, Tq, Tk, d, mask shape or None, block_bytes, max_rows, group_bytes): every block layout
# the chooser makes: remainder row blocks, divisor row blocks, several groups per block, one
# block, cross-attention (Tq != Tk), row-broadcast and head-broadcast masks.
CASES = [
  (2, 3, 37, 37, 8, None, 4 * 37 * 8, 0, 1),  # 37 prime: 8-row blocks + 5
  (2, 3, 37, 37, 8, (2, 1, 37, 37), 4 * 37 * 8, 0, 1),
  (1, 2, 29, 31, 16, (1, 2, 1, 31), 10**9, 0, 10**9),  # one block, 2 groups
  (2, 2, 41, 23, 8, (2, 2, 41, 23), 4 * 23 * 7, 0, 1),  # 41 prime, Tq > Tk
  (1, 4, 30, 30, 8, None, 10**9, 7, 1),  # max_rows 7 -> 6-row blocks
  (3, 2, 12, 45, 8, (12, 45), 10**9, 0, 4 * 12 * 45 * 3),  # 2-D mask; 3 groups per block
]


@pytest.mark.parametrize("case", CASES)
def test_blockwise_matches_reference_fp32(case):
  B, h, tq, tk, d, mshape, bb, mr, gby = case
  rng = np.random.default_rng(tq * 100 + tk)
  q, k, v = _qkv(rng, B, h, tq, tk, d)
  m = None if mshape is None else _mask(rng, mshape, tq)
  w = jnp.asarray(rng.normal(size=(B, h, tq, d)).astype(np.float32))

  def fused(q, k, v):
    return A.attention_blockwise(q, k, v, mask=m, block_bytes=bb, max_rows=mr, group_bytes=gby)

  def ref(q, k, v):
    return A.attention_reference(q, k, v, mask=m)

  assert _rel(jax.jit(fused)(q, k, v), ref(q, k, v)) <= 1e-5
  gf = jax.jit(jax.grad(lambda *a: jnp.sum(fused(*a) * w), argnums=(0, 1, 2)))(q, k, v)
  gr = jax.grad(lambda *a: jnp.sum(ref(*a) * w), argnums=(0, 1, 2))(q, k, v)
  for name, a, b in zip("qkv", gf, gr):
    assert _rel(a, b) <= 1e-5, name


def test_blockwise_layouts_are_what_the_cases_claim():
  assert A.attention_blocks(6, 37, 37, 4 * 37 * 8, 0, 1) == (1, 8)
  assert A.attention_blocks(2, 29, 31, 10**9, 0, 10**9) == (2, 29)
  assert A.attention_blocks(4, 41, 23, 4 * 23 * 7, 0, 1) == (1, 7)
  assert A.attention_blocks(4, 30, 30, 10**9, 7, 1) == (1, 6)
  assert A.attention_blocks(6, 12, 45, 10**9, 0, 4 * 12 * 45 * 3) == (3, 12)


@pytest.mark.parametrize("masked", [False, True])
def test_blockwise_bf16_close_to_reference(masked):
  """bf16 inputs: both compute logits/softmax in fp32; they differ by where bf16 rounding
  happens (the fused version normalises after PV), so the check is against the fp32 reference
  on the same rounded inputs, at bf16 resolution, and the fused one is never the worse."""
  rng = np.random.default_rng(7)
  B, h, tq, d = 1, 2, 45, 16
  q, k, v = _qkv(rng, B, h, tq, tq, d, jnp.bfloat16)
  m = _mask(rng, (1, 2, tq, tq), tq) if masked else None
  f32 = [x.astype(jnp.float32) for x in (q, k, v)]
  exact = A.attention_reference(*f32, mask=m)
  fused = jax.jit(lambda *a: A.attention_blockwise(*a, mask=m, block_bytes=4 * tq * 8))(q, k, v)
  ref = A.attention_reference(q, k, v, mask=m)
  assert fused.dtype == jnp.bfloat16 and ref.dtype == jnp.bfloat16
  assert _rel(fused, exact) <= 1e-2
  assert _rel(fused, exact) <= _rel(ref, exact) + 1e-3
  w = jnp.asarray(rng.normal(size=(B, h, tq, d)).astype(np.float32))
  loss = lambda f: lambda *a: jnp.sum(f(*a).astype(jnp.float32) * w)  # noqa: E731
  gf = jax.grad(
    loss(lambda *a: A.attention_blockwise(*a, mask=m, block_bytes=4 * tq * 8)), argnums=(0, 1, 2)
  )(q, k, v)
  ge = jax.grad(loss(lambda *a: A.attention_reference(*a, mask=m)), argnums=(0, 1, 2))(*f32)
  for name, a, b in zip("qkv", gf, ge):
    assert a.dtype == jnp.bfloat16
    assert _rel(a, b) <= 3e-2, name


def test_blocks_never_pad_and_respect_budget():
  for groups, tq, tk in [
    (16, 2088, 2088),
    (16, 8232, 8232),
    (128, 261, 261),
    (1, 1, 7),
    (4, 2089, 2089),
    (3, 97, 5),
    (16, 44000, 44000),
  ]:
    for bb in (1, 4 * tk, 2**20, A.DEFAULT_BLOCK_BYTES):
      gb, bq = A.attention_blocks(groups, tq, tk, bb)
      assert groups % gb == 0 and 1 <= bq <= tq
      assert gb * bq * tk * 4 <= max(bb, 4 * tk)  # one row is the floor
      segs = A._row_segments(tq, bq)
      assert sum(rows * n for _, rows, n in segs) == tq  # covers exactly the queries, no pad
      assert len(segs) <= 2
  # Fits: one block, no loop. 2,088 tokens (8 × 224²) is whole rows of one head.
  assert A.attention_blocks(16, 2088, 2088) == (1, 2088)
  assert A.attention_blocks(16, 8232, 8232) == (1, 2058)  # 8 × 448²: 4 blocks per head
  assert A.attention_blocks(128, 261, 261) == (8, 261)  # frame attention at 224²
  assert A.attention_blocks(1, 37, 37, 10**9) == (1, 37)
  # A prime row count takes budget-sized blocks and one remainder instead of 1-row blocks.
  gb, bq = A.attention_blocks(4, 2089, 2089, 4 * 2089 * 100)
  assert (gb, bq) == (1, 100) and A._row_segments(2089, 100)[-1] == (2000, 89, 1)
  assert A.attention_blocks(4, 2088, 2088, 10**12, max_rows=2048)[1] == 1044
  with pytest.raises(ValueError, match="tk must be >= 1"):
    A.attention_blocks(1, 3, 0)


def test_blockwise_jit_vmap_and_degenerate_inputs():
  rng = np.random.default_rng(3)
  q, k, v = _qkv(rng, 2, 2, 9, 9, 8)
  f = jax.vmap(
    lambda q, k, v: A.attention_blockwise(q[None], k[None], v[None], block_bytes=4 * 9 * 4)[0]
  )
  np.testing.assert_allclose(
    np.asarray(jax.jit(f)(q, k, v)),
    np.asarray(A.attention_reference(q, k, v)),
    rtol=1e-5,
    atol=1e-6,
  )
  # All-masked, zero inputs: finite values and gradients, equal to the reference's.
  z = jnp.zeros((1, 1, 5, 4))
  m = jnp.zeros((1, 1, 5, 5), bool)
  for f in (A.attention_blockwise, A.attention_reference):
    out, g = jax.value_and_grad(lambda q: jnp.sum(f(q, z + 1.0, z + 2.0, mask=m)))(z)
    assert np.isfinite(float(out)) and np.isfinite(np.asarray(g)).all()
  np.testing.assert_allclose(np.asarray(A.attention_blockwise(z, z, z + 3.0, mask=m)), 3.0)


def test_bad_shapes_raise_with_names():
  q = jnp.zeros((1, 2, 5, 8))
  with pytest.raises(ValueError, match="dot_product_attention: incompatible"):
    A.dot_product_attention(q, jnp.zeros((1, 2, 5, 4)), jnp.zeros((1, 2, 5, 4)))
  with pytest.raises(ValueError, match="attention_blockwise: mask"):
    A.attention_blockwise(q, q, q, mask=jnp.ones((3, 5), bool))
  with pytest.raises(ValueError, match=r"must be \[B, h, T, d\]"):
    A.dot_product_attention(q[0], q[0], q[0])


# ----------------------------------------------------------------------------- selection
def test_select_attention_per_platform(monkeypatch):
  monkeypatch.delenv("ARTSPLAT_ATTENTION", raising=False)
  sel = A.select_attention
  assert sel("cpu", jnp.float32, 64, 2088, 2088, False) == "blockwise"
  assert sel("cpu", jnp.float32, 64, 2088, 2088, False, native_available=True) == "native"
  assert sel("cpu", jnp.float32, 64, 2088, 2088, True, native_available=True) == "blockwise"
  assert sel("cpu", jnp.bfloat16, 64, 2088, 2088, False, native_available=True) == "blockwise"
  assert sel("gpu", jnp.float32, 64, 2088, 2088, False, native_available=True) == "blockwise"
  assert sel("cpu", jnp.float32, 64, 8, 8, False, "native") == "blockwise"  # not built
  assert sel("cpu", jnp.float32, 64, 8, 8, False, "blockwise", True) == "blockwise"
  assert sel("cpu", jnp.bfloat16, 64, 2088, 2088, True) == "blockwise"
  assert sel("gpu", jnp.bfloat16, 64, 2088, 2088, False) == "cudnn"
  assert sel("cuda", jnp.float16, 128, 7, 9, True) == "cudnn"
  assert sel("gpu", jnp.float32, 64, 2088, 2088, False) == "blockwise"  # cuDNN: bf16/fp16
  assert sel("gpu", jnp.bfloat16, 256, 2088, 2088, False) == "blockwise"
  assert sel("rocm", jnp.bfloat16, 64, 2088, 2088, False) == "blockwise"
  assert sel("tpu", jnp.bfloat16, 64, 2048, 2048, False) == "splash"
  assert sel("tpu", jnp.float32, 64, 2048, 1024, False) == "splash"
  assert sel("tpu", jnp.bfloat16, 64, 2088, 2088, False) == "blockwise"  # not 128-multiples
  assert sel("tpu", jnp.bfloat16, 64, 2048, 2048, True) == "blockwise"  # dynamic mask
  # Overrides: argument, then environment; platform kernels still need their conditions.
  assert sel("cpu", jnp.float32, 64, 8, 8, False, "reference") == "reference"
  assert sel("cpu", jnp.bfloat16, 64, 8, 8, False, "cudnn") == "blockwise"
  assert sel("gpu", jnp.bfloat16, 64, 8, 8, False, "blockwise") == "blockwise"
  monkeypatch.setenv("ARTSPLAT_ATTENTION", "reference")
  assert sel("gpu", jnp.bfloat16, 64, 8, 8, False) == "reference"
  monkeypatch.setenv("ARTSPLAT_ATTENTION", "flash")
  with pytest.raises(ValueError, match="ARTSPLAT_ATTENTION"):
    sel("cpu", jnp.float32, 64, 8, 8, False)


def test_dot_product_attention_on_cpu_without_the_native_library(monkeypatch):
  monkeypatch.delenv("ARTSPLAT_ATTENTION", raising=False)
  monkeypatch.setattr(A.native, "available", lambda: False)
  calls = []
  real = A.attention_blockwise
  monkeypatch.setattr(A, "attention_blockwise", lambda *a, **kw: calls.append(kw) or real(*a, **kw))
  rng = np.random.default_rng(0)
  q, k, v = _qkv(rng, 1, 2, 10, 10, 8)
  out = A.dot_product_attention(q, k, v, q_chunk=4)
  assert calls and calls[0]["max_rows"] == 4
  assert _rel(out, A.attention_reference(q, k, v)) <= 1e-5


def test_dot_product_attention_on_cpu_uses_native_for_fp32_without_mask(monkeypatch):
  monkeypatch.delenv("ARTSPLAT_ATTENTION", raising=False)
  monkeypatch.setattr(A.native, "available", lambda: True)
  calls = []
  monkeypatch.setattr(A, "attention_native", lambda *a, **kw: calls.append("native") or a[0])
  monkeypatch.setattr(A, "attention_blockwise", lambda *a, **kw: calls.append("blockwise") or a[0])
  rng = np.random.default_rng(0)
  q, k, v = _qkv(rng, 1, 2, 10, 10, 8)
  A.dot_product_attention(q, k, v)
  A.dot_product_attention(q, k, v, mask=jnp.ones((10, 10), bool))
  A.dot_product_attention(*(x.astype(jnp.bfloat16) for x in (q, k, v)))
  assert calls == ["native", "blockwise", "blockwise"]


# ----------------------------------------------------------------------------- native (CPU)
needs_native = pytest.mark.skipif(
  not A.native.available(), reason="native CPU attention could not be built here"
)

# (B, h, Tq, Tk, d, dv): odd and prime token counts (key columns padded to 16 inside), several
# row blocks with a remainder (Tq 300: 96-row blocks; Tk 2100: 30-row blocks), Tq != Tk, head
# widths that are not a multiple of the 16-float tile (the value tail), a single key.
NATIVE_CASES = [
  (2, 3, 37, 37, 8, 8),
  (1, 2, 29, 31, 16, 24),
  (2, 2, 41, 23, 20, 20),
  (1, 1, 300, 300, 64, 64),
  (1, 2, 45, 2100, 64, 64),
  (1, 2, 7, 1, 32, 32),
]


@needs_native
@pytest.mark.parametrize("case", NATIVE_CASES)
def test_native_matches_reference_fp32(case):
  B, h, tq, tk, d, dv = case
  rng = np.random.default_rng(tq * 100 + tk)
  q, k, _ = _qkv(rng, B, h, tq, tk, d)
  v = jnp.asarray(rng.normal(size=(B, h, tk, dv)).astype(np.float32))
  w = jnp.asarray(rng.normal(size=(B, h, tq, dv)).astype(np.float32))
  assert _rel(jax.jit(A.attention_native)(q, k, v), A.attention_reference(q, k, v)) <= 1e-5
  gn = jax.jit(jax.grad(lambda *a: jnp.sum(A.attention_native(*a) * w), argnums=(0, 1, 2)))(q, k, v)
  gr = jax.grad(lambda *a: jnp.sum(A.attention_reference(*a) * w), argnums=(0, 1, 2))(q, k, v)
  for name, a, b in zip("qkv", gn, gr):
    if np.abs(np.asarray(b)).max() == 0:  # one key: dq = dk = 0 exactly; fp32 noise vs dv
      assert np.abs(np.asarray(a)).max() <= 1e-5 * np.abs(np.asarray(gr[2])).max(), name
    else:
      assert _rel(a, b) <= 1e-5, name


@needs_native
def test_native_statistics_are_the_blockwise_ones_and_extremes_stay_finite():
  rng = np.random.default_rng(5)
  q, k, v = _qkv(rng, 1, 4, 50, 70, 16)
  G = 4
  qg, kg, vg = (x.reshape(G, x.shape[2], 16) for x in (q, k, v))
  o, ms, l = A.native.attention_fwd(qg, kg, vg)
  o2, ms2, l2 = A._blockwise_fwd_impl(qg, kg, vg, None, 1, 50)
  for a, b in ((o, o2), (ms, ms2), (l, l2)):
    assert _rel(a, b) <= 1e-5
  # Huge logits (nearly one-hot rows) and all-zero inputs (uniform rows): finite, as the twin.
  for scale in (40.0, 0.0):
    qs = q * scale
    out = A.attention_native(qs, k * (scale > 0), v)
    assert np.isfinite(np.asarray(out)).all()
    assert _rel(out, A.attention_reference(qs, k * (scale > 0), v)) <= 1e-5
  with pytest.raises(ValueError, match="attention_native: float32 only"):
    A.attention_native(*(x.astype(jnp.bfloat16) for x in (q, k, v)))


@needs_native
def test_native_under_vmap_and_in_a_model_block():
  rng = np.random.default_rng(8)
  q, k, v = _qkv(rng, 3, 2, 19, 19, 8)
  f = jax.jit(jax.vmap(lambda q, k, v: A.attention_native(q[None], k[None], v[None])[0]))
  assert _rel(f(q, k, v), A.attention_reference(q, k, v)) <= 1e-5


@pytest.mark.parametrize(
  "platform,kernel", [("gpu", "attention_cudnn"), ("tpu", "attention_splash")]
)
def test_platform_kernel_failure_falls_back_to_xla(monkeypatch, platform, kernel):
  """On CPU the cuDNN call itself raises ("cuDNN is not detected") while tracing; the splash
  kernel is made to raise. Both must fall back to the blockwise XLA version with a warning."""
  monkeypatch.delenv("ARTSPLAT_ATTENTION", raising=False)
  monkeypatch.setattr(A, "_platform", lambda: platform)
  if kernel == "attention_splash":

    def boom(*a, **kw):
      raise NotImplementedError("no TPU here")

    monkeypatch.setattr(A, "attention_splash", boom)
  rng = np.random.default_rng(1)
  q, k, v = _qkv(rng, 1, 2, 128, 128, 64, jnp.bfloat16)
  with warnings.catch_warnings(record=True) as w:
    warnings.simplefilter("always")
    # A fresh function: jit caches traces per function, and the choice is made while tracing.
    out = jax.jit(lambda q, k, v: A.dot_product_attention(q, k, v))(q, k, v)
  assert any("blockwise XLA" in str(x.message) for x in w)
  exact = A.attention_reference(*(x.astype(jnp.float32) for x in (q, k, v)))
  assert _rel(out, exact) <= 1e-2


def test_splash_kernel_matches_reference_in_interpret_mode():
  """The TPU kernel's numerics, run by Pallas' interpreter on CPU (values and dq)."""
  rng = np.random.default_rng(5)
  q, k, v = _qkv(rng, 1, 1, 128, 128, 64)
  out = A.attention_splash(q, k, v, interpret=True)
  assert _rel(out, A.attention_reference(q, k, v)) <= 1e-5
  g = jax.grad(lambda q: jnp.sum(A.attention_splash(q, k, v, interpret=True) ** 2))(q)
  gr = jax.grad(lambda q: jnp.sum(A.attention_reference(q, k, v) ** 2))(q)
  assert _rel(g, gr) <= 1e-5
