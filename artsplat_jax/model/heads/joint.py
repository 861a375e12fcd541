"""ArtSplat's joint head (DESIGN decision 3): a dual-branch DPT decoding the joint map.

One DPT trunk (norm, projects, resize layers, rn layers, fusion blocks, output_conv1) whose
weights both branches share. At each of the 4 fusion stages the feature map gets
+ MLP(points) (point map resized to the stage resolution; the MLP is part of the shared trunk)
and is FiLM-modulated, f'' = (1 + Δγ) ⊙ f' + β with (Δγ, β) a linear projection of the branch's
conditioning vector — c_inv for the invariant branch, c_var[s] for the variant branch; separate
projections per branch and stage, zero-initialised so FiLM starts as the identity (a
reparametrisation of the paper's γ). The invariant branch ends in 9 channels (type logits 3, axis
3, pivot 3), the variant in 2 (θ rad, d normalized). Axis channels are normalized safely.

Ablations: no conditioning (c = None: no FiLM, fusion computed once, still two decoders);
"single" mode: one 11-channel decoder, no FiLM.
"""

from __future__ import annotations

from typing import Optional

import jax.numpy as jnp
from flax import nnx

from artsplat_jax.geometry import safe_normalize
from artsplat_jax.geometry.joints import JM_AXIS, JM_CHANNELS, JM_INVARIANT, JM_VARIANT, width
from artsplat_jax.model.conv import Conv2d, resize_bilinear_align_corners
from artsplat_jax.model.heads.dpt import DPTHead, add_pos_embed
from artsplat_jax.model.layers import Linear, Mlp, ReLU


class JointHead(DPTHead):
  def __init__(self, cfg, *, rngs: nnx.Rngs):
    super().__init__(
      dim_in=cfg.token_dim,
      patch=cfg.patch_size,
      features=cfg.dpt_features,
      out_channels=cfg.dpt_out_channels,
      layer_idx=cfg.intermediate_layer_idx,
      out_dim=None,
      hidden=0,
      rngs=rngs,
      dtype=cfg.head_dtype,
      param_dtype=cfg.param_dtype,
    )
    F, F2, hid = cfg.dpt_features, cfg.dpt_features // 2, cfg.joint_head_features_2
    kw = dict(rngs=rngs, dtype=cfg.head_dtype, param_dtype=cfg.param_dtype)
    self.mode = cfg.joint_head_mode
    self.point_mlps = nnx.List([Mlp(3, F, F, **kw) for _ in range(4)])

    def decoder(out):
      return nnx.List([Conv2d(F2, hid, 3, padding=1, **kw), ReLU(), Conv2d(hid, out, 1, **kw)])

    if self.mode == "dual":
      D = cfg.token_dim
      self.film_inv = nnx.List([Linear(D, 2 * F, zero_init=True, **kw) for _ in range(4)])
      self.film_var = nnx.List([Linear(D, 2 * F, zero_init=True, **kw) for _ in range(4)])
      # The invariant channels come first in the joint map, then the variant ones.
      self.out_inv = decoder(width(JM_INVARIANT))
      self.out_var = decoder(width(JM_VARIANT))
    else:
      self.out_single = decoder(JM_CHANNELS)

  def _hook(self, points, film, cond):
    def hook(stage, f):
      p = resize_bilinear_align_corners(points.astype(f.dtype), f.shape[1:3])
      f = f + self.point_mlps[stage](p).astype(f.dtype)
      if cond is not None:
        gb = film[stage](cond).astype(f.dtype)  # [N, 2F]
        g, b = jnp.split(gb, 2, axis=-1)
        f = (1.0 + g)[:, None, None, :] * f + b[:, None, None, :]
      return f

    return hook

  def _decode(self, rn, hook, decoder, H, W):
    out = resize_bilinear_align_corners(self.scratch.fuse(rn, hook), (H, W))
    out = add_pos_embed(out, W, H)
    for m in decoder:
      out = m(out)
    return out

  def __call__(
    self,
    tokens,
    points,
    patch_start: int,
    c_inv: Optional[jnp.ndarray] = None,
    c_var: Optional[jnp.ndarray] = None,
  ):
    """tokens: aggregator outputs [N, P, 2C]; points [N, H, W, 3] (canonical normalized world);
    c_inv, c_var: [N, 2C] per-frame conditioning (None = no FiLM). -> joint map [N, H, W, 11]:
    0–2 type logits, 3–5 unit axis (0 where the raw axis is 0), 6–8 pivot, 9 θ, 10 d."""
    H, W = points.shape[1], points.shape[2]
    rn = self.scratch.project(self.reassemble(tokens, patch_start, H, W))
    if self.mode == "single":
      out = self._decode(rn, self._hook(points, None, None), self.out_single, H, W)
    elif c_inv is None:
      # No state signal: FiLM is off and both branches see the same fused features.
      feat = resize_bilinear_align_corners(
        self.scratch.fuse(rn, self._hook(points, None, None)), (H, W)
      )
      feat = add_pos_embed(feat, W, H)
      outs = []
      for dec in (self.out_inv, self.out_var):
        o = feat
        for m in dec:
          o = m(o)
        outs.append(o)
      out = jnp.concatenate(outs, -1)
    else:
      inv = self._decode(rn, self._hook(points, self.film_inv, c_inv), self.out_inv, H, W)
      var = self._decode(rn, self._hook(points, self.film_var, c_var), self.out_var, H, W)
      out = jnp.concatenate([inv, var], -1)
    out = out.astype(jnp.float32)
    return jnp.concatenate(
      [out[..., : JM_AXIS.start], safe_normalize(out[..., JM_AXIS]), out[..., JM_AXIS.stop :]], -1
    )
