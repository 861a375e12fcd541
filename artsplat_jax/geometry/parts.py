"""Part-level quantities from per-pixel predictions and GT part labels, and the stage-2
articulation of per-pixel Gaussians by them (DESIGN decision 4).

During training the parts are known: pixel n carries the GT part label p_n (-1 background,
0 static base, k >= 1 moving part k) and part k's GT joint type. Everything that moves a part
is *predicted* and therefore receives gradient from the rendering loss:
  axis_p, pivot_p = mean of the invariant joint-map predictions over part p's pixels in all
                    states (the axis is re-normalized safely);
  v̄_p^(s)        = mean of θ (revolute) or d (prismatic) over part p's pixels in state s.
A Gaussian born in state s_n is moved to state s* by Δ = v̄_p^(s*) − v̄_p^(s_n) with the paper's
articulation transform (`geometry.articulate`). Background and base Gaussians do not move; a
part that is not visible in s* or in s_n has no defined v̄ there and does not move either.

Used by the consistency loss (`part_means`), the rendering loss and stage-2 training
(`gaussians_to_state`); pure jnp, jit/vmap/grad-safe like the rest of geometry.
"""

import jax.numpy as jnp

from artsplat_jax.geometry._safe import safe_normalize
from artsplat_jax.geometry.articulation import articulate
from artsplat_jax.geometry.joints import (
  JM_AXIS,
  JM_PIVOT,
  JOINT_INFO,
  MOVING_TYPES,
  JointType,
)


def part_means(values, part, mask, num_parts):
  """Per-state, per-part mean of per-pixel values.

  values: [S, V, H, W, C]; part: [S, V, H, W] int (-1 bg); mask: [S, V, H, W] bool;
  num_parts: K (labels 0..K-1). Returns (means [S, K, C], counts [S, K]); means are 0 where a
  part has no pixel in a state.
  """
  onehot = ((part[..., None] == jnp.arange(num_parts)) & mask[..., None]).astype(values.dtype)
  counts = jnp.sum(onehot, axis=(1, 2, 3))
  sums = jnp.einsum("svhwk,svhwc->skc", onehot, values)
  return sums / jnp.maximum(counts, 1.0)[..., None], counts


def part_joints(joint_map, part, mask, joint_type):
  """Part-level joints from the per-pixel joint map and GT part labels.

  Args:
    joint_map: [S, V, H, W, 11] predicted joint map (canonical normalized frame).
    part: [S, V, H, W] int32 GT part labels; mask: [S, V, H, W] bool foreground.
    joint_type: [K] int32 GT joint type per part row (row 0 = base).

  Returns:
    dict: axis [K, 3] unit (0 for absent parts), pivot [K, 3], value [S, K] (θ rad for revolute,
    d normalized units for prismatic, 0 otherwise), present [S, K] bool.
  """
  k = joint_type.shape[-1]
  means, counts = part_means(joint_map.astype(jnp.float32), part, mask, k)  # [S,K,11], [S,K]
  tot = jnp.sum(counts, axis=0)  # [K]
  lines = slice(JM_AXIS.start, JM_PIVOT.stop)  # axis and pivot, averaged over all states
  inv = jnp.einsum("sk,skc->kc", counts, means[..., lines]) / jnp.maximum(tot, 1.0)[:, None]
  n_axis = JM_AXIS.stop - JM_AXIS.start
  value = jnp.zeros_like(means[..., 0])  # static: 0
  for t in reversed(MOVING_TYPES):
    value = jnp.where(joint_type == t, means[..., JOINT_INFO[t].value_channel], value)
  return dict(
    axis=safe_normalize(inv[:, :n_axis]), pivot=inv[:, n_axis:], value=value, present=counts > 0
  )


def gaussians_to_state(means, quats, joint_map, part, mask, joint_type, target):
  """Move every state's per-pixel Gaussians to articulation state `target`.

  Args:
    means: [S, V, H, W, 3] Gaussian centres (canonical normalized); quats: [S, V, H, W, 4] wxyz.
    joint_map, part, mask, joint_type: as in `part_joints`.
    target: int (static) or int32 [] index of the target state s*.

  Returns:
    (means' [S, V, H, W, 3], quats' [S, V, H, W, 4]).
  """
  pj = part_joints(joint_map, part, mask, joint_type)
  n_states = means.shape[0]
  lbl = jnp.clip(part, 0, None)  # bg -> row 0 (static) below
  moving = (part >= 1) & (joint_type[lbl] != JointType.STATIC)
  state_of = jnp.arange(n_states).reshape((n_states,) + (1,) * (part.ndim - 1))
  v_src = pj["value"][state_of, lbl]  # [S, V, H, W]
  v_tgt = pj["value"][target][lbl]
  ok = moving & pj["present"][state_of, lbl] & pj["present"][target][lbl]
  delta = jnp.where(ok, v_tgt - v_src, 0.0)
  jtype = jnp.where(ok, joint_type[lbl], JointType.STATIC)
  return articulate(means, quats, jtype, pj["axis"][lbl], pj["pivot"][lbl], delta)
