"""L_joint (paper Eq. 5): per-pixel supervision of the 11-channel joint map.

  L_joint = CE(type) + |a − a*|_1 + d_perp(p, p*; a*) + H(θ, θ*) + H(d, d*)

`type_balance=True` (default False = the paper) replaces the CE's plain mean over foreground
pixels by the mean over the classes present in the example of each class's mean CE. Static pixels
are ~3/4 of the foreground, and a small model trained from scratch settles on predicting
"static" everywhere (then inference finds no part); balancing removes that optimum without a
tuned class weight.

Each term is a masked mean over its own pixel set (static shapes, 0 when the set is empty):
  - CE on the type logits (channels 0–2) over all foreground pixels;
  - L1 on the axis (3–5, summed over xyz) over moving pixels (revolute or prismatic). Static
    pixels have GT axis 0 and a unit-normalized prediction can never reach it, so the paper's
    "per-pixel" axis term is read as applying where an axis exists;
  - d_perp of the pivot (6–8) from the GT axis line over revolute pixels (a prismatic joint's
    pivot does not affect its motion; inference clusters prismatic parts on the axis alone);
  - Huber on θ (9) over revolute pixels and on d (10) over prismatic pixels (paper).

`theta_beta` / `d_beta` (default None = the paper's Huber) make that term the smooth L1 of
scale beta, Huber(δ=beta) / beta: quadratic within beta, slope 1 beyond, like the axis term.
The paper's Huber with δ = 1 stays quadratic over the whole range of d (normalized units, a
drawer travels ≈ 0.1) and most of θ's, so its gradient is the residual itself: ≈ 0.05 per
prismatic pixel against the axis term's 1. On the tiny model (RESULTS session 20) the smooth L1
helped single-joint Ang_m / Pos_m and θ at equal steps, but did not make the d channel learn.
Pixel sets come from the GT one-hot type channels of `batch["joint_map"]` and `batch["mask"]`.
"""

import jax
import jax.numpy as jnp

from artsplat_jax.geometry import perpendicular_distance
from artsplat_jax.geometry.joints import (
  JM_AXIS,
  JM_CHANNELS,
  JM_D,
  JM_PIVOT,
  JM_THETA,
  JM_TYPE,
  JointType,
)
from artsplat_jax.losses._masked import field, huber, masked_mean


def _value_term(residual, cfg, name):
  """Per-pixel loss of a joint value residual: the paper's Huber(huber_delta_<name>), or the
  smooth L1 Huber(beta) / beta when `<name>_beta` is set."""
  beta = cfg.get(f"{name}_beta", None)
  if beta is None:
    return huber(residual, cfg[f"huber_delta_{name}"])
  if not beta > 0:
    raise ValueError(f"joint_loss: {name}_beta must be > 0 or None, got {beta}")
  return huber(residual, beta) / beta


def joint_loss(preds, batch, cfg):
  """Joint-map loss of one example.

  Args:
    preds: `joint_map` [S, V, H, W, 11] (0–2 logits, 3–5 unit axis, 6–8 pivot, 9 θ rad, 10 d),
      canonical normalized frame.
    batch: `joint_map` [S, V, H, W, 11] (GT, type one-hot), `mask` [S, V, H, W] bool.
    cfg: `huber_delta_theta`, `huber_delta_d`, optional `type_balance` (bool, default False),
      optional `theta_beta`, `d_beta` (float > 0 or None, default None: the paper's Huber).

  Returns:
    dict: joint_type, joint_axis, joint_pivot, joint_theta, joint_d, joint (their sum).
  """
  pred = field(preds, "joint_map").astype(jnp.float32)
  gt, fg = batch["joint_map"], batch["mask"]
  if pred.shape != gt.shape or pred.shape[-1] != JM_CHANNELS or fg.shape != gt.shape[:-1]:
    raise ValueError(
      f"joint_loss: pred {pred.shape}, GT {gt.shape} must be [S,V,H,W,11] and "
      f"mask {fg.shape} [S,V,H,W]"
    )
  onehot = gt[..., JM_TYPE]
  rev = fg & (onehot[..., JointType.REVOLUTE] > 0.5)
  pri = fg & (onehot[..., JointType.PRISMATIC] > 0.5)
  ce = -jnp.sum(onehot * jax.nn.log_softmax(pred[..., JM_TYPE], axis=-1), axis=-1)
  axis_l1 = jnp.sum(jnp.abs(pred[..., JM_AXIS] - gt[..., JM_AXIS]), axis=-1)
  dperp = perpendicular_distance(pred[..., JM_PIVOT], gt[..., JM_PIVOT], gt[..., JM_AXIS])
  if cfg.get("type_balance", False):
    cls = [fg & (onehot[..., c] > 0.5) for c in JointType]
    present = jnp.stack([jnp.any(m) for m in cls]).astype(jnp.float32)
    per_cls = jnp.stack([masked_mean(ce, m) for m in cls])
    joint_type = jnp.sum(per_cls * present) / jnp.maximum(jnp.sum(present), 1.0)
  else:
    joint_type = masked_mean(ce, fg)
  out = dict(
    joint_type=joint_type,
    joint_axis=masked_mean(axis_l1, rev | pri),
    joint_pivot=masked_mean(dperp, rev),
    joint_theta=masked_mean(
      _value_term(pred[..., JM_THETA] - gt[..., JM_THETA], cfg, "theta"), rev
    ),
    joint_d=masked_mean(_value_term(pred[..., JM_D] - gt[..., JM_D], cfg, "d"), pri),
  )
  out["joint"] = sum(
    out[k] for k in ("joint_type", "joint_axis", "joint_pivot", "joint_theta", "joint_d")
  )
  return out
