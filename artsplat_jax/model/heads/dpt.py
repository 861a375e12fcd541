"""VGGT's DPT head (reference §4): reassemble 4 aggregator layers, fuse, decode to dense maps.

Channels-last throughout. Sub-module names mirror VGGT's state dict (`norm`, `projects.j`,
`resize_layers.j`, `scratch.layer{k}_rn`, `scratch.refinenet{k}`, `scratch.output_conv1/2`).
Details that decide exact parity: the 0.1·sincos positional embedding added after each
projection and after the final resize, align_corners=True bilinear resizes, ConvTranspose
reassembly, and the residual unit's relu(x) skip (PyTorch's in-place ReLU).
"""

from __future__ import annotations

from typing import Callable, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from artsplat_jax.model.conv import Conv2d, ConvTranspose2d, resize_bilinear_align_corners
from artsplat_jax.model.layers import Identity, LayerNorm, ReLU


# ------------------------------------------------------------------ positional embedding
def _uv_grid(n_w: int, n_h: int, aspect: float) -> np.ndarray:
  """VGGT's normalized UV grid [n_h, n_w, 2] (x, y), spans ±(ar/diag, 1/diag)·(n−1)/n."""
  diag = (aspect**2 + 1.0) ** 0.5
  sx, sy = aspect / diag, 1.0 / diag
  xs = np.linspace(-sx * (n_w - 1) / n_w, sx * (n_w - 1) / n_w, n_w, dtype=np.float32)
  ys = np.linspace(-sy * (n_h - 1) / n_h, sy * (n_h - 1) / n_h, n_h, dtype=np.float32)
  uu, vv = np.meshgrid(xs, ys, indexing="xy")
  return np.stack([uu, vv], -1)


def _sincos(dim: int, pos: np.ndarray, omega_0: float = 100.0) -> np.ndarray:
  """[len(pos), dim]: [sin(p ω_k) for k] ‖ [cos(p ω_k) for k], ω_k = ω_0^(−k/(dim/2)), fp64."""
  omega = np.arange(dim // 2, dtype=np.float64) / (dim / 2.0)
  omega = 1.0 / omega_0**omega
  out = pos.reshape(-1).astype(np.float64)[:, None] * omega[None, :]
  return np.concatenate([np.sin(out), np.cos(out)], axis=1)


def dpt_pos_embed(
  n_h: int, n_w: int, channels: int, img_w: int, img_h: int, ratio: float = 0.1
) -> np.ndarray:
  """ratio · sincos embedding [n_h, n_w, channels] of the UV grid (x first, then y), fp32.

  The aspect ratio is the image's (img_w / img_h), not the map's.
  """
  grid = _uv_grid(n_w, n_h, img_w / img_h).reshape(-1, 2)
  emb = np.concatenate(
    [_sincos(channels // 2, grid[:, 0]), _sincos(channels // 2, grid[:, 1])], axis=-1
  ).astype(np.float32)
  return (emb.reshape(n_h, n_w, channels) * ratio).astype(np.float32)


def add_pos_embed(x, img_w: int, img_h: int, ratio: float = 0.1):
  """x [N, h, w, C] + 0.1·sincos(UV grid of the image's aspect) (= `dpt_pos_embed`).

  The first C/2 channels depend on the column only and the last C/2 on the row only, so the
  embedding is built in-graph from [w, C/2] and [h, C/2] tables (no h·w·C program constant).
  """
  n_h, n_w, C = x.shape[1], x.shape[2], x.shape[3]
  grid = _uv_grid(n_w, n_h, img_w / img_h)
  ex = (_sincos(C // 2, grid[0, :, 0]) * ratio).astype(np.float32)  # [w, C/2] from x
  ey = (_sincos(C // 2, grid[:, 0, 1]) * ratio).astype(np.float32)  # [h, C/2] from y
  ex = jnp.broadcast_to(jnp.asarray(ex, x.dtype)[None], (n_h, n_w, C // 2))
  ey = jnp.broadcast_to(jnp.asarray(ey, x.dtype)[:, None], (n_h, n_w, C // 2))
  return x + jnp.concatenate([ex, ey], axis=-1)


# ------------------------------------------------------------------ fusion blocks
class ResidualConvUnit(nnx.Module):
  """relu(x) + conv2(relu(conv1(relu(x)))): the skip is relu(x) (VGGT's in-place ReLU)."""

  def __init__(self, features: int, *, rngs: nnx.Rngs, dtype="float32", param_dtype="float32"):
    kw = dict(rngs=rngs, padding=1, dtype=dtype, param_dtype=param_dtype)
    self.conv1 = Conv2d(features, features, 3, **kw)
    self.conv2 = Conv2d(features, features, 3, **kw)

  def __call__(self, x):
    x = jax.nn.relu(x)
    return x + self.conv2(jax.nn.relu(self.conv1(x)))


class FeatureFusionBlock(nnx.Module):
  """out_conv(resize_ac(RCU2(x0 [+ RCU1(x1)]), size)); size None -> ×2."""

  def __init__(
    self,
    features: int,
    *,
    rngs: nnx.Rngs,
    has_residual: bool = True,
    dtype="float32",
    param_dtype="float32",
  ):
    kw = dict(rngs=rngs, dtype=dtype, param_dtype=param_dtype)
    self.resConfUnit1 = ResidualConvUnit(features, **kw) if has_residual else None
    self.resConfUnit2 = ResidualConvUnit(features, **kw)
    self.out_conv = Conv2d(features, features, 1, **kw)

  def __call__(self, x0, x1=None, size=None):
    out = x0
    if self.resConfUnit1 is not None and x1 is not None:
      out = out + self.resConfUnit1(x1)
    out = self.resConfUnit2(out)
    if size is None:
      size = (2 * out.shape[1], 2 * out.shape[2])
    out = resize_bilinear_align_corners(out, size)
    return self.out_conv(out)


class Scratch(nnx.Module):
  """DPT "scratch": layer{1..4}_rn (3×3, no bias), refinenet{1..4}, output_conv1 (F -> F/2) and,
  when `out_dim` is given, output_conv2 = [3×3 F/2 -> hidden, ReLU, 1×1 hidden -> out_dim]."""

  def __init__(
    self,
    in_channels: Sequence[int],
    features: int,
    *,
    rngs: nnx.Rngs,
    out_dim: Optional[int],
    hidden: int,
    dtype="float32",
    param_dtype="float32",
  ):
    kw = dict(rngs=rngs, dtype=dtype, param_dtype=param_dtype)
    for k, c in enumerate(in_channels, start=1):
      setattr(self, f"layer{k}_rn", Conv2d(c, features, 3, padding=1, bias=False, **kw))
    for k in range(1, 5):
      setattr(self, f"refinenet{k}", FeatureFusionBlock(features, has_residual=(k != 4), **kw))
    self.output_conv1 = Conv2d(features, features // 2, 3, padding=1, **kw)
    if out_dim is not None:
      self.output_conv2 = nnx.List(
        [
          Conv2d(features // 2, hidden, 3, padding=1, **kw),
          ReLU(),
          Conv2d(hidden, out_dim, 1, **kw),
        ]
      )
    else:
      self.output_conv2 = None

  def project(self, layers):
    """The 4 reassembled maps (finest first) -> layer{k}_rn outputs, all `features` wide."""
    return [getattr(self, f"layer{k}_rn")(x) for k, x in enumerate(layers, start=1)]

  def fuse(self, rn, hook: Optional[Callable] = None):
    """layer_rn maps -> output_conv1 features [N, 8h, 8w, F/2].

    `hook(stage, feat)` (stage 0..3 = refinenet4..1 outputs) lets the joint head inject point
    features and FiLM at each fusion stage; None = VGGT's plain fusion.
    """
    hook = hook or (lambda _, f: f)
    out = hook(0, self.refinenet4(rn[3], size=rn[2].shape[1:3]))
    out = hook(1, self.refinenet3(out, rn[2], size=rn[1].shape[1:3]))
    out = hook(2, self.refinenet2(out, rn[1], size=rn[0].shape[1:3]))
    out = hook(3, self.refinenet1(out, rn[0]))
    return self.output_conv1(out)

  def decode(self, x):
    for m in self.output_conv2:
      x = m(x)
    return x


class DPTHead(nnx.Module):
  """VGGT DPTHead. tokens: list of aggregator outputs [N, P, 2C]; returns raw maps.

  `reassemble` -> 4 maps at (4h, 2h, h, ceil(h/2)) resolutions; `features` -> [N, H, W, F/2]
  (fused, resized to the image, + pos-embed); `__call__` -> raw output [N, H, W, out_dim]
  (activations are the caller's: depth exp/expp1, points inv_log/expp1).
  """

  def __init__(
    self,
    *,
    dim_in: int,
    patch: int,
    features: int,
    out_channels: Sequence[int],
    layer_idx: Sequence[int],
    out_dim: Optional[int],
    hidden: int,
    rngs: nnx.Rngs,
    dtype="float32",
    param_dtype="float32",
  ):
    kw = dict(rngs=rngs, dtype=dtype, param_dtype=param_dtype)
    self.patch = patch
    self.layer_idx = tuple(layer_idx)
    self.norm = LayerNorm(dim_in, 1e-5, param_dtype=param_dtype)
    self.projects = nnx.List([Conv2d(dim_in, c, 1, **kw) for c in out_channels])
    oc = out_channels
    self.resize_layers = nnx.List(
      [
        ConvTranspose2d(oc[0], oc[0], 4, **kw),
        ConvTranspose2d(oc[1], oc[1], 2, **kw),
        Identity(),
        Conv2d(oc[3], oc[3], 3, stride=2, padding=1, **kw),
      ]
    )
    self.scratch = Scratch(out_channels, features, out_dim=out_dim, hidden=hidden, **kw)
    self.dtype = dtype

  def reassemble(self, tokens, patch_start: int, H: int, W: int):
    h, w = H // self.patch, W // self.patch
    maps = []
    for j, li in enumerate(self.layer_idx):
      x = tokens[li][:, patch_start:]
      x = self.norm(x).astype(jnp.dtype(self.dtype))
      x = x.reshape(x.shape[0], h, w, x.shape[-1])
      x = self.projects[j](x)
      x = add_pos_embed(x, W, H)
      x = self.resize_layers[j](x)
      maps.append(x)
    return maps

  def features(self, tokens, patch_start: int, H: int, W: int, hook=None):
    rn = self.scratch.project(self.reassemble(tokens, patch_start, H, W))
    out = self.scratch.fuse(rn, hook)
    return resize_bilinear_align_corners(out, (H, W))

  def __call__(self, tokens, patch_start: int, H: int, W: int):
    out = add_pos_embed(self.features(tokens, patch_start, H, W), W, H)
    return self.scratch.decode(out)


def dpt_head_from_cfg(cfg, out_dim, hidden, rngs, with_output=True):
  """A DPTHead with the config's shared DPT layout (dim_in 2C, features, out_channels, layers)."""
  return DPTHead(
    dim_in=cfg.token_dim,
    patch=cfg.patch_size,
    features=cfg.dpt_features,
    out_channels=cfg.dpt_out_channels,
    layer_idx=cfg.intermediate_layer_idx,
    out_dim=out_dim if with_output else None,
    hidden=hidden,
    rngs=rngs,
    dtype=cfg.head_dtype,
    param_dtype=cfg.param_dtype,
  )


def activate_depth(raw):
  """Depth head: depth = exp(x[..., 0]), conf = 1 + exp(x[..., 1]). raw [..., 2] -> ([...], [...])."""
  return jnp.exp(raw[..., 0].astype(jnp.float32)), 1.0 + jnp.exp(raw[..., -1].astype(jnp.float32))


def activate_points(raw):
  """Point head: inv_log sign(x)·(exp|x| − 1) on [..., :3], conf expp1 on [..., 3]."""
  xyz = raw[..., :3].astype(jnp.float32)
  return jnp.sign(xyz) * jnp.expm1(jnp.abs(xyz)), 1.0 + jnp.exp(raw[..., 3].astype(jnp.float32))
