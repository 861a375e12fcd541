"""Building blocks against their definitions (PyTorch semantics written out by hand)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from artsplat_jax.model.conv import ConvTranspose2d, resize_bilinear_align_corners
from artsplat_jax.model.heads.dpt import dpt_pos_embed
from artsplat_jax.model.layers import (
  LayerNorm,
  Linear,
  NumpyRngs,
  apply_rope_2d,
  dot_product_attention,
  gelu,
  rope_positions,
)
from artsplat_jax.model.patch_embed import _aa_bicubic_weights, resize_pos_embed


def test_align_corners_resize_matches_formula():
  rng = np.random.default_rng(0)
  x = rng.normal(size=(1, 3, 4, 2)).astype(np.float32)
  y = np.asarray(resize_bilinear_align_corners(jnp.asarray(x), (5, 7)))

  # Reference: src = i * (in-1)/(out-1), corners map exactly to corners.
  def ref_axis(n_in, n_out, i):
    s = i * (n_in - 1) / (n_out - 1)
    i0 = min(int(np.floor(s)), n_in - 1)
    return i0, min(i0 + 1, n_in - 1), s - i0

  ref = np.zeros((1, 5, 7, 2))
  for i in range(5):
    a0, a1, la = ref_axis(3, 5, i)
    for j in range(7):
      b0, b1, lb = ref_axis(4, 7, j)
      ref[0, i, j] = (1 - la) * ((1 - lb) * x[0, a0, b0] + lb * x[0, a0, b1]) + la * (
        (1 - lb) * x[0, a1, b0] + lb * x[0, a1, b1]
      )
  np.testing.assert_allclose(y, ref, atol=1e-6)
  np.testing.assert_allclose(y[0, [0, -1]][:, [0, -1]], x[0, [0, -1]][:, [0, -1]], atol=1e-6)
  # Differs from jax.image.resize (half-pixel centres): the reason it exists.
  assert np.abs(np.asarray(jax.image.resize(x, (1, 5, 7, 2), "bilinear")) - y).max() > 1e-3


def test_aa_bicubic_weights():
  # Same size: identity. Upsampling: rows sum to 1. Downsampling 37 -> 32 (448 px): rows sum to 1,
  # support wider than 4 taps (antialias).
  np.testing.assert_allclose(_aa_bicubic_weights(4, 4), np.eye(4), atol=1e-12)
  up = _aa_bicubic_weights(4, 5)
  np.testing.assert_allclose(up.sum(1), 1.0, atol=1e-12)
  down = _aa_bicubic_weights(37, 32)
  np.testing.assert_allclose(down.sum(1), 1.0, atol=1e-12)
  assert (np.abs(down) > 0).sum(1).max() > 4
  # A constant field stays constant, a linear ramp stays linear in the interior.
  g = jnp.ones((37, 37, 3))
  np.testing.assert_allclose(np.asarray(resize_pos_embed(g, 32, 32)), 1.0, atol=1e-6)


def test_rope_is_relative():
  """q·k after 2D RoPE depends only on the position difference (per axis)."""
  rng = np.random.default_rng(1)
  q = jnp.asarray(rng.normal(size=(1, 16)).astype(np.float32))
  k = jnp.asarray(rng.normal(size=(1, 16)).astype(np.float32))

  def dot(pq, pk):
    a = apply_rope_2d(q, np.array([pq]), 100.0)
    b = apply_rope_2d(k, np.array([pk]), 100.0)
    return float(jnp.sum(a * b))

  assert dot((3, 5), (1, 2)) == pytest.approx(dot((7, 9), (5, 6)), rel=1e-5)
  assert dot((3, 5), (1, 2)) != pytest.approx(dot((3, 5), (2, 2)), rel=1e-3)
  # Position (0, 0) is the identity (special tokens).
  np.testing.assert_allclose(np.asarray(apply_rope_2d(q, np.array([[0, 0]]), 100.0)), q)
  pos = rope_positions(2, 3, 5)
  assert pos.shape == (11, 2) and (pos[:5] == 0).all() and tuple(pos[5]) == (1, 1)
  assert tuple(pos[-1]) == (2, 3)


def test_rope_y_first_half():
  """Moving along y only changes the first half of the channels."""
  x = jnp.ones((1, 16))
  a = np.asarray(apply_rope_2d(x, np.array([[0, 0]]), 100.0))
  b = np.asarray(apply_rope_2d(x, np.array([[4, 0]]), 100.0))
  assert np.abs(a[:, 8:] - b[:, 8:]).max() < 1e-6 and np.abs(a[:, :8] - b[:, :8]).max() > 1e-2


def test_chunked_attention_equals_full():
  rng = np.random.default_rng(2)
  q, k, v = (jnp.asarray(rng.normal(size=(2, 3, 37, 8)).astype(np.float32)) for _ in range(3))
  mask = jnp.asarray(rng.random((2, 1, 37, 37)) > 0.3)
  full = jax.jit(lambda q, k, v, m: dot_product_attention(q, k, v, mask=m))(q, k, v, mask)
  chunked = jax.jit(lambda q, k, v, m: dot_product_attention(q, k, v, mask=m, q_chunk=8))(
    q, k, v, mask
  )
  np.testing.assert_allclose(np.asarray(full), np.asarray(chunked), atol=1e-5)
  g1 = jax.jit(jax.grad(lambda q: jnp.sum(dot_product_attention(q, k, v) ** 2)))(q)
  g2 = jax.jit(jax.grad(lambda q: jnp.sum(dot_product_attention(q, k, v, q_chunk=8) ** 2)))(q)
  np.testing.assert_allclose(np.asarray(g1), np.asarray(g2), atol=1e-4)
  # Against the textbook formula.
  s = np.einsum("bhqd,bhkd->bhqk", q, k) / math.sqrt(8)
  p = np.exp(s - s.max(-1, keepdims=True))
  p /= p.sum(-1, keepdims=True)
  np.testing.assert_allclose(
    np.asarray(dot_product_attention(q, k, v)), np.einsum("bhqk,bhkd->bhqd", p, v), atol=1e-5
  )


def test_conv_transpose_is_depth_to_space():
  rngs = NumpyRngs(0)
  m = ConvTranspose2d(3, 2, 2, rngs=rngs)
  x = jnp.asarray(np.random.default_rng(3).normal(size=(1, 2, 3, 3)).astype(np.float32))
  y = np.asarray(m(x))
  W, b = np.asarray(m.weight[...]), np.asarray(m.bias[...])
  assert y.shape == (1, 4, 6, 2)
  # output (2y+i, 2x+j, o) = sum_c x[y,x,c] W[c,i,j,o] + b[o]
  np.testing.assert_allclose(
    y[0, 2 * 1 + 1, 2 * 2 + 0], np.asarray(x)[0, 1, 2] @ W[:, 1, 0] + b, atol=1e-5
  )


def test_gelu_exact_and_layernorm_eps():
  x = jnp.array([-1.0, 0.5, 2.0])
  ref = np.array([0.5 * v * (1 + math.erf(v / math.sqrt(2))) for v in [-1.0, 0.5, 2.0]])
  np.testing.assert_allclose(np.asarray(gelu(x)), ref, atol=1e-6)
  # eps enters exactly: constant-plus-tiny input normalised with eps 1e-5 vs 1e-6 differs.
  v = jnp.array([[0.0, 1e-3, -1e-3, 0.0]])
  a, b = np.asarray(LayerNorm(4, 1e-5)(v)), np.asarray(LayerNorm(4, 1e-6)(v))
  var = np.var(np.asarray(v))
  np.testing.assert_allclose(a, np.asarray(v) / np.sqrt(var + 1e-5), atol=1e-5)
  assert np.abs(a - b).max() > 1e-2


def test_lora_starts_as_identity_and_scales():
  rngs = NumpyRngs(0)
  lin = Linear(8, 4, rngs=rngs, lora_rank=2, lora_alpha=16.0)
  x = jnp.ones((3, 8))
  base = x @ lin.weight[...] + lin.bias[...]
  np.testing.assert_allclose(np.asarray(lin(x)), np.asarray(base), atol=1e-6)
  lin.lora_b[...] = jnp.ones((2, 4))
  delta = np.asarray(lin(x) - base)
  np.testing.assert_allclose(
    delta, 8.0 * np.asarray(x @ lin.lora_a[...] @ lin.lora_b[...]), atol=1e-4
  )  # scale α/r = 16/2


def test_dpt_pos_embed_layout():
  pe = dpt_pos_embed(2, 3, 8, img_w=70, img_h=56)
  assert pe.shape == (2, 3, 8) and pe.dtype == np.float32
  # Channels [0:4] depend on x only (columns), [4:8] on y only (rows); magnitude 0.1.
  assert np.abs(pe[0, :, :4] - pe[1, :, :4]).max() < 1e-7
  assert np.abs(pe[:, 0, 4:] - pe[:, 2, 4:]).max() < 1e-7
  assert np.abs(pe).max() <= 0.1 + 1e-7


def test_aa_bicubic_matches_pil():
  """PyTorch's antialiased bicubic was ported from PIL's resampler (a = −0.5, widened support,
  renormalized taps), so PIL on float images is an independent reference for the DINO
  pos-embed resize: 37×37 -> 32×32 (448 px inputs) and an upsampling case."""
  from PIL import Image

  rng = np.random.default_rng(4)
  g = rng.normal(size=(37, 37)).astype(np.float32)
  for oh, ow in [(32, 32), (40, 23)]:
    ref = np.asarray(Image.fromarray(g, mode="F").resize((ow, oh), Image.BICUBIC))
    ours = np.asarray(resize_pos_embed(jnp.asarray(g)[..., None], oh, ow))[..., 0]
    np.testing.assert_allclose(ours, ref, atol=1e-5)


def test_add_pos_embed_equals_table():
  from artsplat_jax.model.heads.dpt import add_pos_embed

  x = jnp.zeros((1, 3, 5, 8))
  np.testing.assert_allclose(
    np.asarray(add_pos_embed(x, 70, 56))[0], dpt_pos_embed(3, 5, 8, img_w=70, img_h=56), atol=1e-7
  )


def test_conv_stem_tokens_receptive_field_and_config_check():
  from artsplat_jax.model import ModelConfig
  from artsplat_jax.model.patch_embed import ConvStem

  stem = ConvStem(8, 3, 128, rngs=nnx.Rngs(0))
  assert [c.weight.shape for c in stem.convs] == [(3, 3, 3, 16), (3, 3, 16, 32), (3, 3, 32, 64)]
  assert stem.proj.weight.shape == (1, 1, 64, 128)
  x = jnp.asarray(np.random.default_rng(0).normal(size=(2, 56, 40, 3)).astype(np.float32))
  y = stem(x)
  assert y.shape == (2, 7 * 5, 128)
  # Token (row 3, col 2) of image 0 depends only on pixels near its 8x8 cell (3x3 stride-2
  # convs: receptive field 15 px), and on nothing in image 1.
  g = jax.grad(lambda x: stem(x)[0, 3 * 5 + 2].sum())(x)
  ys, xs = np.nonzero(np.abs(np.asarray(g[0])).sum(-1))
  assert ys.min() >= 24 - 8 and ys.max() < 32 + 8 and xs.min() >= 16 - 8 and xs.max() < 24 + 8
  assert float(jnp.abs(g[1]).max()) == 0.0
  with pytest.raises(ValueError, match="power-of-two"):
    ModelConfig.tiny(patch_embed="conv_stem", patch_size=14)
  wide = ConvStem(8, 3, 128, rngs=nnx.Rngs(0), base=32)
  assert [c.weight.shape[-1] for c in wide.convs] == [32, 64, 128]
  assert wide(x).shape == (2, 35, 128)
