"""AnySplat's Gaussian parameter head (reference §7.3) and its activations (§7.5).

The head is VGGT's DPT trunk up to output_conv1, then: align_corners resize to (H, W), + ReLU(7×7
conv of the raw [0, 1] RGB) (`input_merger.0`), + 0.1·sincos pos-embed, `output_conv2` =
[3×3 -> hidden, ReLU, 1×1 -> 83 + 1]. Output is raw (AnySplat never applies its activation
arguments): channels [0] opacity logit, [1:4] scale, [4:8] rotation xyzw, [8:83] SH colour-major
(R's 25, G's 25, B's 25), [83] voxel-merge confidence logit.

API: `GaussianHead.__call__` -> raw output (what the model maps over frame chunks);
`GaussianHead.outputs(raw)` / `gaussian_outputs(raw, degree)` -> `GaussianOutputs(raw Gaussian
channels, merge confidence, activated Gaussians)`: the one place that splits the 83 | 1
channels and activates them (the model and tests/test_anysplat_golden.py both call it).
Pinned to AnySplat's own PyTorch head by tests/fixtures/anysplat_tiny (every stage).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from artsplat_jax.geometry import xyzw_to_wxyz
from artsplat_jax.model.conv import Conv2d, resize_bilinear_align_corners
from artsplat_jax.model.heads.dpt import DPTHead, add_pos_embed
from artsplat_jax.model.layers import ReLU


class GaussianHead(DPTHead):
  """State-dict names as AnySplat's `gaussian_param_head.*` (VGGT_DPT_GS_Head)."""

  def __init__(self, cfg, *, rngs: nnx.Rngs):
    F2 = cfg.dpt_features // 2
    super().__init__(
      dim_in=cfg.token_dim,
      patch=cfg.patch_size,
      features=cfg.dpt_features,
      out_channels=cfg.dpt_out_channels,
      layer_idx=cfg.intermediate_layer_idx,
      out_dim=cfg.raw_gs_dim + 1,
      hidden=cfg.gs_head_features_2,
      rngs=rngs,
      dtype=cfg.head_dtype,
      param_dtype=cfg.param_dtype,
    )
    kw = dict(rngs=rngs, dtype=cfg.head_dtype, param_dtype=cfg.param_dtype)
    self.input_merger = nnx.List([Conv2d(3, F2, 7, padding=3, **kw), ReLU()])
    self.sh_degree = cfg.sh_degree

  def __call__(self, tokens, images, patch_start: int, *, return_stages: bool = False):
    """tokens: aggregator outputs {layer index: [N, P, 2C]} (or a list by layer); images
    [N, H, W, 3] in [0, 1] (not normalized). -> raw [N, H, W, 3(deg+1)² + 8 + 1] (84 at
    degree 4), or (raw, stages) with `return_stages`: the intermediate maps, channels last,
    named as the AnySplat fixture's `stage/*` keys (reassemble/j = resize_layers.j outputs,
    fused = output_conv1 output, merger = input_merger output, pre_conv2 = output_conv2 input).
    """
    H, W = images.shape[1], images.shape[2]
    maps = self.reassemble(tokens, patch_start, H, W)
    fused = self.scratch.fuse(self.scratch.project(maps))
    merged = images.astype(fused.dtype)
    for m in self.input_merger:
      merged = m(merged)
    x = add_pos_embed(resize_bilinear_align_corners(fused, (H, W)) + merged, W, H)
    raw = self.scratch.decode(x)
    if not return_stages:
      return raw
    stages = {f"reassemble/{j}": r for j, r in enumerate(maps)}
    stages.update(fused=fused, merger=merged, pre_conv2=x)
    return raw, stages

  def outputs(self, raw) -> "GaussianOutputs":
    """Raw head output [..., raw_gs_dim + 1] -> `GaussianOutputs` (see `gaussian_outputs`)."""
    return gaussian_outputs(raw, self.sh_degree)


class GaussianOutputs(NamedTuple):
  """What the Gaussian head gives the model, leading dims as its input.

  raw [..., 3(deg+1)² + 8] float32 Gaussian channels (opacity logit, scale, rotation xyzw, SH);
  merge_conf [...] float32 voxel-merge confidence logit (no activation, as AnySplat);
  gaussians: `activate_gaussians(raw, degree)` (opacities, scales, quats wxyz, sh [..., K, 3]).
  """

  raw: jnp.ndarray
  merge_conf: jnp.ndarray
  gaussians: dict


def gaussian_outputs(raw, degree: int) -> GaussianOutputs:
  """Split the head's raw output [..., 3(deg+1)² + 9] into the Gaussian channels and the last
  (merge confidence) channel, and activate the Gaussians (AnySplat's encoder glue:
  `feats, conf = out[..., :83], out[..., 83]`, then the adapter)."""
  raw = raw.astype(jnp.float32)
  g_raw = raw[..., :-1]
  return GaussianOutputs(
    raw=g_raw, merge_conf=raw[..., -1], gaussians=activate_gaussians(g_raw, degree)
  )


def sh_mask(degree: int) -> np.ndarray:
  """AnySplat's per-coefficient SH damping [(degree+1)²]: 1 for l=0, 0.1·0.25^l for l >= 1."""
  m = np.ones(((degree + 1) ** 2,), np.float32)
  for l in range(1, degree + 1):
    m[l * l : (l + 1) * (l + 1)] = 0.1 * 0.25**l
  return m


def activate_gaussians(raw, degree: int):
  """AnySplat's UnifiedGaussianAdapter on raw channels [..., 83] (merge-conf excluded).

  -> dict(opacities [...] = sigmoid(f0), scales [..., 3] = min(0.001·softplus(f1:4), 0.3) (std
  devs, normalized world units), quats [..., 4] wxyz = f4:8/(|f4:8| + 1e-8) reordered from xyzw,
  sh [..., K, 3] = f8: reshaped colour-major (3, K), times sh_mask, transposed; K = (deg+1)²).
  """
  K = (degree + 1) ** 2
  if raw.shape[-1] != 8 + 3 * K:
    raise ValueError(
      f"activate_gaussians: raw has {raw.shape[-1]} channels; SH degree {degree} "
      f"needs 1 + 3 + 4 + 3·{K} = {8 + 3 * K}"
    )
  raw = raw.astype(jnp.float32)
  opac = jax.nn.sigmoid(raw[..., 0])
  scales = jnp.minimum(0.001 * jax.nn.softplus(raw[..., 1:4]), 0.3)
  q = raw[..., 4:8]
  # +1e-8 as AnySplat; the sqrt is kept off 0 so the gradient at q = 0 stays finite.
  q = q / (jnp.sqrt(jnp.sum(q * q, -1, keepdims=True) + 1e-30) + 1e-8)
  sh = raw[..., 8 : 8 + 3 * K].reshape(raw.shape[:-1] + (3, K)) * jnp.asarray(sh_mask(degree))
  return dict(opacities=opac, scales=scales, quats=xyzw_to_wxyz(q), sh=jnp.swapaxes(sh, -1, -2))
