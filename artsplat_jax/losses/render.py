"""L_rgb (paper Eq. 8): render the articulated Gaussians and compare with the input images.

  L_rgb = MSE + λ_lpips · LPIPS(VGG16),  λ_lpips = 0.1 (paper).

Stage 2 (DESIGN decision 4, AnySplat §7.7): for every state s*, all S·V·H·W per-pixel Gaussians
are moved to s* by GT part labels (`geometry.parts.gaussians_to_state`) and rendered at the V
input views of s* with the *predicted* cameras; the renders are compared with the V input images
of s*. The intrinsics get VGGT's integer-pixel convention converted to the rasterizer's
pixel-centre one (`geometry.vggt_to_pixel_center_K`), since the means were unprojected with it.

Held-out views (DESIGN decision 4's "may add held-out GT views"; `target_weight` > 0, off by
default and in the paper's configs): the same moved Gaussians are also rendered at each state's
T target views (`data.num_target_views`: batch keys target_images [S, T, H, W, 3],
target_extrinsics [S, T, 3, 4] canonical frame, target_intrinsics [S, T, 3, 3] pixel-centre
convention) with their *GT* cameras and compared with those images (MSE): input views alone
can be reproduced by each view's own splats while the other views' stay out of the way
(behind the surface, faint, view-dependent in colour), which held-out views penalize.
"""

import jax.numpy as jnp

from artsplat_jax.geometry import to_homogeneous, vggt_to_pixel_center_K
from artsplat_jax.losses._masked import field


def rgb_loss(rendered, target, cfg, lpips_params=None):
  """MSE + lpips_weight · LPIPS between rendered and target images.

  rendered, target: [N, H, W, 3] in [0, 1]. cfg: `lpips_weight`. lpips_params: from
  `lpips.load_params` (required when lpips_weight > 0).
  Returns dict: rgb_mse, rgb_lpips, rgb.
  """
  if rendered.shape != target.shape:
    raise ValueError(f"rgb_loss: rendered {rendered.shape} vs target {target.shape}")
  mse = jnp.mean((rendered.astype(jnp.float32) - target) ** 2)
  if cfg.lpips_weight > 0:
    if lpips_params is None:
      raise ValueError("rgb_loss: lpips_weight > 0 but no LPIPS parameters were given")
    # imported here, not at the top: the package must not import `losses.lpips` itself, or
    # `python -m artsplat_jax.losses.lpips` (its weight converter) warns from runpy
    from artsplat_jax.losses.lpips import lpips

    lp = jnp.mean(lpips(lpips_params, rendered.astype(jnp.float32), target))
  else:
    lp = jnp.zeros((), jnp.float32)
  return dict(rgb_mse=mse, rgb_lpips=lp, rgb=mse + cfg.lpips_weight * lp)


def render_states(preds, batch, cfg, targets: bool = False):
  """Render every state's input views from the Gaussians of all states moved to that state.

  preds: `gaussians` (means/quats/scales/opacities/sh with leading [S, V, H, W]), `joint_map`,
  `extrinsics` [S, V, 3, 4], `intrinsics` [S, V, 3, 3]. batch: `part`, `mask`, `joint_type`,
  `images`. cfg: `background` (3 floats), `gaussian_stride` (int; 1 = every pixel's Gaussian).
  targets: render each state's held-out views instead, at the GT cameras of the batch's
    target_extrinsics / target_intrinsics [S, T, ...] -> colours [S, T, H, W, 3].
  Returns ([S, V, H, W, 3] rendered colours, overflow [] bool): overflow is True when any
  render ran out of its static pair/tile buckets (its image is then incomplete; the trainer logs
  it as `rgb_overflow` so a too-small bucket never goes unnoticed).
  """
  from artsplat_jax.geometry.parts import gaussians_to_state
  from artsplat_jax.splat import render_views  # the rasterizer is only needed in stage 2

  g = field(preds, "gaussians")
  jmap = field(preds, "joint_map")
  if targets:
    extri = batch["target_extrinsics"].astype(jnp.float32)
    Ks = batch["target_intrinsics"].astype(jnp.float32)  # GT: pixel-centre convention already
  else:
    extri = field(preds, "extrinsics")
    Ks = vggt_to_pixel_center_K(field(preds, "intrinsics"))
  n_states, _, h, w = batch["images"].shape[:4]
  st = int(cfg.gaussian_stride)
  sub = lambda x: x[:, :, ::st, ::st]
  bg = jnp.asarray(tuple(cfg.background), jnp.float32)
  out = []
  overflow = jnp.zeros((), bool)
  for s in range(n_states):
    means, quats = gaussians_to_state(
      g.means, g.quats, jmap, batch["part"], batch["mask"], batch["joint_type"], s
    )
    flat = lambda x, tail: sub(x).reshape((-1,) + tail)
    res = render_views(
      flat(means, (3,)),
      flat(quats, (4,)),
      flat(g.scales, (3,)),
      sub(g.opacities).reshape(-1),
      flat(g.sh, g.sh.shape[-2:]),
      to_homogeneous(extri[s]),
      Ks[s],
      h,
      w,
      background=bg,
    )
    out.append(res.color)
    overflow = overflow | jnp.any(res.overflow)
  return jnp.stack(out), overflow


def render_loss(preds, batch, cfg, lpips_params=None):
  """Stage-2 rendering loss of one example. Returns dict: rgb_mse, rgb_lpips, rgb (+
  rgb_target_mse when cfg.target_weight > 0: rgb then adds target_weight · that MSE)."""
  rendered, overflow = render_states(preds, batch, cfg)
  h, w = rendered.shape[-3:-1]
  out = rgb_loss(
    rendered.reshape(-1, h, w, 3), batch["images"].reshape(-1, h, w, 3), cfg, lpips_params
  )
  weight = float(cfg.get("target_weight", 0.0))
  if weight > 0:
    if "target_images" not in batch:
      raise ValueError(
        "loss.rgb.target_weight > 0 needs held-out views in the batch: set "
        "data.num_target_views > 0 (stored datasets)"
      )
    shown, t_overflow = render_states(preds, batch, cfg, targets=True)
    t_mse = jnp.mean((shown - batch["target_images"].astype(jnp.float32)) ** 2)
    out["rgb_target_mse"] = t_mse
    out["rgb"] = out["rgb"] + weight * t_mse
    overflow = overflow | t_overflow
  out["rgb_overflow"] = overflow.astype(jnp.float32)
  return out
