"""Patch embeds: a plain conv (tiny configs), a conv stem (a tiny-config option) and DINOv2 ViT
with registers (VGGT-1B: ViT-L/14 reg4).

All map ImageNet-normalized images [N, H, W, 3] (H, W multiples of the patch) to patch tokens
[N, h·w, C], row-major, h = H/patch, w = W/patch.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from artsplat_jax.model.conv import Conv2d
from artsplat_jax.model.layers import Block, LayerNorm, as_dtype, call_block, const, trunc_normal


class PatchEmbed(nnx.Module):
  """Conv k = stride = patch -> [N, h·w, C] (PyTorch names: `proj.weight`, `proj.bias`)."""

  def __init__(
    self,
    patch: int,
    in_ch: int,
    dim: int,
    *,
    rngs: nnx.Rngs,
    dtype="float32",
    param_dtype="float32",
  ):
    self.proj = Conv2d(
      in_ch, dim, patch, stride=patch, rngs=rngs, dtype=dtype, param_dtype=param_dtype
    )

  def __call__(self, x):
    y = self.proj(x)
    N, h, w, C = y.shape
    return y.reshape(N, h * w, C)


class ConvStem(nnx.Module):
  """Early-convolution patch embed: log2(patch) 3×3 stride-2 convs with ReLU (channels
  `dim`/2^k, doubling toward dim/2, at least 16; or `base`, 2·base, 4·base, ... when `base` > 0),
  then a 1×1 conv to `dim` -> [N, h·w, C] with
  h = H/patch. A from-scratch option of the tiny configs (issue 13): a linear patch projection
  gives a transformer little to recognise or match views with, and early convolutions are the
  known fix for ViTs that learn slowly (Xiao et al. 2021). `patch` must be a power of two;
  params `convs/<i>/{weight,bias}`, `proj/{weight,bias}`.
  """

  def __init__(
    self,
    patch: int,
    in_ch: int,
    dim: int,
    *,
    rngs: nnx.Rngs,
    base: int = 0,
    dtype="float32",
    param_dtype="float32",
  ):
    n = int(round(math.log2(patch)))
    if patch < 2 or 2**n != patch:
      raise ValueError(f"ConvStem: patch must be a power of two >= 2, got {patch}")
    if base > 0:
      chans = [in_ch] + [base * 2**i for i in range(n)]
    else:
      chans = [in_ch] + [max(16, dim // 2 ** (n - i)) for i in range(n)]
    conv = dict(rngs=rngs, dtype=dtype, param_dtype=param_dtype)
    self.convs = nnx.List(
      [Conv2d(chans[i], chans[i + 1], 3, stride=2, padding=1, **conv) for i in range(n)]
    )
    self.proj = Conv2d(chans[-1], dim, 1, **conv)

  def __call__(self, x):
    for c in self.convs:
      x = jax.nn.relu(c(x))
    y = self.proj(x)
    N, h, w, C = y.shape
    return y.reshape(N, h * w, C)


# ------------------------------------------------------------------ bicubic (antialias) resize
def _aa_bicubic_weights(n_in: int, n_out: int) -> np.ndarray:
  """[n_out, n_in] weights of PyTorch's interpolate(mode="bicubic", antialias=True), one axis.

  PyTorch's antialiased kernels (PIL-style) use the cubic with a = −0.5, a support widened by
  the scale when downsampling, taps clipped to the image (no border replication) and weights
  renormalized to sum 1; align_corners=False, size given explicitly (scale = n_in / n_out).
  """
  a = -0.5

  def cubic(x):
    x = abs(x)
    if x < 1.0:
      return ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
    if x < 2.0:
      return (((x - 5.0) * x + 8.0) * x - 4.0) * a
    return 0.0

  scale = n_in / n_out
  support = 2.0 * scale if scale >= 1.0 else 2.0
  invscale = 1.0 / scale if scale >= 1.0 else 1.0
  m = np.zeros((n_out, n_in), np.float64)
  for i in range(n_out):
    center = scale * (i + 0.5)
    xmin = max(int(center - support + 0.5), 0)
    xmax = min(int(center + support + 0.5), n_in)
    ws = np.array([cubic((j + xmin - center + 0.5) * invscale) for j in range(xmax - xmin)])
    total = ws.sum()
    if total != 0.0:
      ws = ws / total
    m[i, xmin:xmax] = ws
  return m


def resize_pos_embed(grid, out_h: int, out_w: int):
  """Resize a positional-embedding grid [G_h, G_w, C] to [out_h, out_w, C] (bicubic + AA, fp32).

  Matches DINOv2's interpolate_pos_encoding with interpolate_antialias=True and
  interpolate_offset=0 (explicit output size). Identity when the size already matches.
  """
  gh, gw = grid.shape[0], grid.shape[1]
  if (gh, gw) == (out_h, out_w):
    return grid
  mh = jnp.asarray(_aa_bicubic_weights(gh, out_h), jnp.float32)
  mw = jnp.asarray(_aa_bicubic_weights(gw, out_w), jnp.float32)
  g = grid.astype(jnp.float32)
  g = jnp.einsum("oh,hwc->owc", mh, g)
  return jnp.einsum("pw,owc->opc", mw, g)


class DinoV2(nnx.Module):
  """DINOv2 ViT with register tokens, as nested in VGGT's aggregator (`patch_embed.*`).

  Tokens: conv patches -> prepend cls -> + pos_embed (patch part resized bicubic+AA to (h, w);
  cls slot kept) -> insert `register_tokens` after cls (no pos-embed) -> blocks (LN eps 1e-6,
  LayerScale, exact GELU, no qk-norm, no RoPE) -> final LN -> keep the h·w patch tokens.
  `mask_token` exists only for checkpoint compatibility (unused, as in VGGT).
  x [N, H, W, 3] (ImageNet-normalized) -> [N, h·w, C].
  """

  def __init__(
    self,
    *,
    patch: int,
    dim: int,
    depth: int,
    num_heads: int,
    mlp_ratio: float,
    num_register_tokens: int,
    pos_grid: int,
    rngs: nnx.Rngs,
    lora_rank: int = 0,
    lora_alpha: float = 16.0,
    dtype="float32",
    param_dtype="float32",
    remat: bool = False,
    q_chunk: int = 0,
  ):
    pdt = as_dtype(param_dtype)
    self.patch_embed = PatchEmbed(patch, 3, dim, rngs=rngs, dtype=dtype, param_dtype=param_dtype)
    self.cls_token = nnx.Param(trunc_normal(rngs.params(), (1, 1, dim), 1e-6, pdt))
    self.pos_embed = nnx.Param(
      trunc_normal(rngs.params(), (1, 1 + pos_grid * pos_grid, dim), 0.02, pdt)
    )
    self.register_tokens = nnx.Param(
      trunc_normal(rngs.params(), (1, num_register_tokens, dim), 1e-6, pdt)
    )
    self.mask_token = nnx.Param(const((1, dim), 0.0, pdt))
    self.blocks = nnx.List(
      [
        Block(
          dim,
          num_heads,
          rngs=rngs,
          mlp_ratio=mlp_ratio,
          norm_eps=1e-6,
          init_values=1.0,
          qk_norm=False,
          rope_freq=0.0,
          lora_rank=lora_rank,
          lora_alpha=lora_alpha,
          dtype=dtype,
          param_dtype=param_dtype,
          q_chunk=q_chunk,
        )
        for _ in range(depth)
      ]
    )
    self.norm = LayerNorm(dim, 1e-6, param_dtype=param_dtype)
    self.pos_grid = pos_grid
    self.remat = remat

  def __call__(self, x):
    N, H, W, _ = x.shape
    p = self.patch_embed.proj.kernel
    h, w = H // p, W // p
    tok = self.patch_embed(x).astype(jnp.float32)  # [N, h·w, C]
    C = tok.shape[-1]
    pe = self.pos_embed[...].astype(jnp.float32)
    g = self.pos_grid
    patch_pe = resize_pos_embed(pe[0, 1:].reshape(g, g, C), h, w).reshape(1, h * w, C)
    cls = jnp.broadcast_to(self.cls_token[...].astype(jnp.float32) + pe[:, :1], (N, 1, C))
    tok = tok + patch_pe
    reg = jnp.broadcast_to(
      self.register_tokens[...].astype(jnp.float32), (N,) + self.register_tokens.shape[1:]
    )
    tok = jnp.concatenate([cls, reg, tok], axis=1)
    for blk in self.blocks:
      tok = call_block(blk, self.remat, tok)
    tok = self.norm(tok)
    return tok[:, -h * w :]


def pos_grid_for(img_size: int, patch: int) -> int:
  """Side of the stored DINO pos-embed grid for a training resolution (518/14 = 37)."""
  return int(math.ceil(img_size / patch))
