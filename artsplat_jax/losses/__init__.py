"""Training losses: pure `(preds, batch, cfg) -> dict of named scalars` for one example.

`compute_losses` combines them with the paper's weights (Sec. 4.1):
  L_stage1 = 3 L_pose + 3 L_depth + 5 L_joint + 0.5 L_consist + 0.1 L_smooth
  L_stage2 = L_stage1 + 1 · L_rgb,   L_rgb = MSE + 0.1 LPIPS
Stage 1 vs 2 is only `cfg.weights.rgb` (0 or > 0); `cfg.weights.points` (default 0) adds VGGT's
point-map loss as an auxiliary (needs the point head). Every term is a static-shape masked mean
that is 0, not NaN, on an empty mask. The trainer vmaps over the objects of a batch.
"""

from artsplat_jax.losses.consistency import consistency_loss, part_means
from artsplat_jax.losses.depth import depth_loss, gradient_loss
from artsplat_jax.losses.joint import joint_loss
from artsplat_jax.losses.points import points_loss
from artsplat_jax.losses.pose import (
  pose_bins_loss,
  pose_bins_rel_loss,
  pose_loss,
  pose_object_loss,
)
from artsplat_jax.losses.render import render_loss, render_states, rgb_loss
from artsplat_jax.losses.smooth import smooth_loss

# term -> (loss function, name of its sub-config in `loss`, or None). Every function is
# f(preds, batch, sub_cfg) -> dict holding at least the term's own key; `rgb` also takes the
# LPIPS weights. `points` (VGGT's point-map loss) and `pose_object` (the camera loss on the
# head's object-frame cameras, with `model.camera_object_frame`) and `pose_bins` (the
# viewpoint-bin cross-entropy, with `model.camera_view_bins`) and `pose_bins_rel` (the
# relative-azimuth one, with `model.camera_view_bins_relative`) are auxiliaries outside the
# paper, off by default.
_TERMS = {
  "pose": (pose_loss, "pose"),
  "pose_object": (pose_object_loss, "pose"),
  "pose_bins": (pose_bins_loss, None),
  "pose_bins_rel": (pose_bins_rel_loss, None),
  "depth": (depth_loss, "depth"),
  "joint": (joint_loss, "joint"),
  "consist": (consistency_loss, None),
  "smooth": (smooth_loss, "smooth"),
  "points": (points_loss, "points"),
  "rgb": (render_loss, "rgb"),
}


def compute_losses(preds, batch, cfg, lpips_params=None):
  """All loss terms of one example and their weighted total.

  Args:
    preds: Predictions of one example (leading [S, V]).
    batch: one training example (see docs/INTERFACES.md).
    cfg: the config's `loss` ConfigDict: `weights.{pose,pose_object,depth,joint,consist,smooth,
      points,rgb}`
      (a missing weight is 0) and the per-term sub-configs `pose`, `depth`, `joint`, `smooth`,
      `points`, `rgb`.
    lpips_params: LPIPS weights, needed when weights.rgb > 0 and rgb.lpips_weight > 0.

  Returns:
    dict of scalars: every named sub-term, each term's value, and "total". A term of weight 0
    is not computed and not in the dict: a head that only it reads (the joint head in a
    pose-only stage, the point head, the renderer) is then dead code that XLA removes.
  """
  unknown = set(cfg.weights.keys()) - set(_TERMS)
  if unknown:
    raise ValueError(f"loss.weights: unknown terms {sorted(unknown)}; known {tuple(_TERMS)}")
  out, total = {}, 0.0
  for name, (fn, sub) in _TERMS.items():
    w = cfg.weights.get(name, 0.0)
    if w == 0:
      continue
    sub_cfg = None if sub is None else cfg[sub]
    out.update(
      fn(preds, batch, sub_cfg, lpips_params) if name == "rgb" else fn(preds, batch, sub_cfg)
    )
    total = total + w * out[name]
  out["total"] = total
  return out


__all__ = [
  "compute_losses",
  "consistency_loss",
  "depth_loss",
  "gradient_loss",
  "joint_loss",
  "part_means",
  "points_loss",
  "pose_loss",
  "pose_bins_loss",
  "pose_bins_rel_loss",
  "pose_object_loss",
  "render_loss",
  "render_states",
  "rgb_loss",
  "smooth_loss",
]
