"""Training losses: pure `(preds, batch, cfg) -> dict of named scalars` for one example.

`compute_losses` combines them with the paper's weights (Sec. 4.1):
  L_stage1 = 3 L_pose + 3 L_depth + 5 L_joint + 0.5 L_consist + 0.1 L_smooth
  L_stage2 = L_stage1 + 1 · L_rgb,   L_rgb = MSE + 0.1 LPIPS
Stage 1 vs 2 is only `cfg.weights.rgb` (0 or > 0). Every term is a static-shape masked mean
that is 0, not NaN, on an empty mask. The trainer vmaps over the objects of a batch.
"""

from artsplat_jax.losses.consistency import consistency_loss, part_means
from artsplat_jax.losses.depth import depth_loss, gradient_loss
from artsplat_jax.losses.joint import joint_loss
from artsplat_jax.losses.pose import pose_loss
from artsplat_jax.losses.render import render_loss, render_states, rgb_loss
from artsplat_jax.losses.smooth import smooth_loss

_TERMS = ("pose", "depth", "joint", "consist", "smooth", "rgb")


def compute_losses(preds, batch, cfg, lpips_params=None):
  """All loss terms of one example and their weighted total.

  Args:
    preds: Predictions of one example (leading [S, V]).
    batch: one training example (see docs/INTERFACES.md).
    cfg: the config's `loss` ConfigDict: `weights.{pose,depth,joint,consist,smooth,rgb}` and the
      per-term sub-configs `pose`, `depth`, `joint`, `smooth`, `rgb`.
    lpips_params: LPIPS weights, needed when weights.rgb > 0 and rgb.lpips_weight > 0.

  Returns:
    dict of scalars: every named sub-term, each term's value, and "total".
  """
  unknown = set(cfg.weights.keys()) - set(_TERMS)
  if unknown:
    raise ValueError(f"loss.weights: unknown terms {sorted(unknown)}; known {_TERMS}")
  w = cfg.weights
  out = {}
  out.update(pose_loss(preds, batch, cfg.pose))
  out.update(depth_loss(preds, batch, cfg.depth))
  out.update(joint_loss(preds, batch, cfg.joint))
  out.update(consistency_loss(preds, batch, None))
  out.update(smooth_loss(preds, batch, cfg.smooth))
  total = sum(w[k] * out[k] for k in _TERMS[:-1])
  if w.rgb > 0:
    out.update(render_loss(preds, batch, cfg.rgb, lpips_params))
    total = total + w.rgb * out["rgb"]
  out["total"] = total
  return out


__all__ = ["compute_losses", "consistency_loss", "depth_loss", "gradient_loss", "joint_loss",
           "part_means", "pose_loss", "render_loss", "render_states", "rgb_loss", "smooth_loss"]
