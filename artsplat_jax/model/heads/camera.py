"""VGGT's camera head (reference §3): iterative adaLN-modulated trunk over the camera tokens.

Input: the last aggregator layer's camera tokens [N, 2C] of all N frames (the trunk attends
across frames). Output: `iterations` activated pose encodings [T, N, 9] (VGGT "absT_quaR_FoV":
t [0:3], quaternion xyzw [3:7] un-normalized, FoV (h, w) [7:9] radians after ReLU).
The next iteration sees the raw running encoding with stop_gradient, as VGGT's .detach().
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import nnx

from artsplat_jax.model.layers import (
  Block,
  LayerNorm,
  Linear,
  Mlp,
  SiLU,
  as_dtype,
  call_block,
  const,
)


def activate_pose(p):
  """Identity on translation and quaternion, ReLU on the two FoVs. p [..., 9] -> [..., 9]."""
  return jnp.concatenate([p[..., :7], jax.nn.relu(p[..., 7:])], axis=-1)


class CameraHead(nnx.Module):
  """State-dict names as VGGT's `camera_head.*` (trunk.i, token_norm, trunk_norm,
  empty_pose_tokens, embed_pose, poseLN_modulation.1, adaln_norm (no params), pose_branch)."""

  def __init__(
    self,
    *,
    dim_in: int,
    trunk_depth: int,
    num_heads: int,
    mlp_ratio: float = 4.0,
    init_values: float = 0.01,
    rngs: nnx.Rngs,
    dtype="float32",
    param_dtype="float32",
    remat: bool = False,
  ):
    kw = dict(rngs=rngs, dtype=dtype, param_dtype=param_dtype)
    self.trunk = nnx.List(
      [
        Block(dim_in, num_heads, mlp_ratio=mlp_ratio, norm_eps=1e-5, init_values=init_values, **kw)
        for _ in range(trunk_depth)
      ]
    )
    self.token_norm = LayerNorm(dim_in, 1e-5, param_dtype=param_dtype)
    self.trunk_norm = LayerNorm(dim_in, 1e-5, param_dtype=param_dtype)
    self.empty_pose_tokens = nnx.Param(const((1, 1, 9), 0.0, as_dtype(param_dtype)))
    self.embed_pose = Linear(9, dim_in, **kw)
    self.poseLN_modulation = nnx.List([SiLU(), Linear(dim_in, 3 * dim_in, **kw)])
    self.adaln_norm = LayerNorm(dim_in, 1e-6, affine=False)
    self.pose_branch = Mlp(dim_in, dim_in // 2, 9, **kw)
    self.remat = remat

  def __call__(self, cam_tokens, iterations: int = 4, return_features: bool = False):
    """cam_tokens [N, 2C] -> activated encodings [iterations, N, 9] (fp32); with
    `return_features` also the last iteration's normalized trunk output [N, 2C] (what the
    pose branch reads; the view-bin classifier of `camera_view_bins` reads it too)."""
    t = self.token_norm(cam_tokens)[None]  # [1, N, 2C]
    N = t.shape[1]
    raw = None
    outs = []
    for _ in range(iterations):
      if raw is None:
        u = self.embed_pose(jnp.broadcast_to(self.empty_pose_tokens[...], (1, N, 9)))
      else:
        u = self.embed_pose(jax.lax.stop_gradient(raw))
      mod = u
      for m in self.poseLN_modulation:
        mod = m(mod)
      shift, scale, gate = jnp.split(mod.astype(jnp.float32), 3, axis=-1)
      m = gate * (self.adaln_norm(t) * (1.0 + scale) + shift) + t
      for blk in self.trunk:
        m = call_block(blk, self.remat, m)
      feats = self.trunk_norm(m)
      delta = self.pose_branch(feats).astype(jnp.float32)
      raw = delta if raw is None else raw + delta
      outs.append(activate_pose(raw))
    encs = jnp.stack(outs)[:, 0]
    return (encs, feats[0].astype(jnp.float32)) if return_features else encs
