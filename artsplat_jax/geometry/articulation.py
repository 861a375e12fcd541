"""The articulation transform of the paper (Eq. 4), applied per Gaussian.

Joint types and their transforms: `geometry.joints` (`JointType`, `JOINT_INFO`). Frames: means, axis and pivot in one common
world frame (the canonical normalized frame in this project); delta is an angle in radians
(revolute) or a displacement in the units of `means` (prismatic).
"""

import jax.numpy as jnp

from artsplat_jax.geometry._safe import safe_normalize
from artsplat_jax.geometry.joints import JOINT_INFO, MOVING_TYPES


def articulate(means, quats, joint_type, axis, pivot, delta):
  """Move Gaussians rigidly by their joint.

  Args:
    means: [..., 3] Gaussian centres.
    quats: [..., 4] Gaussian rotations, wxyz.
    joint_type: [...] int `JointType` code (0 static / 1 revolute / 2 prismatic).
    axis: [..., 3] joint axis (normalized inside; zero axis = no motion).
    pivot: [..., 3] a point on the axis (revolute only).
    delta: [...] motion Δθ (rad) or Δd.
  All arguments broadcast against each other (e.g. per-part parameters gathered per Gaussian).

  Returns:
    (means' [..., 3], quats' [..., 4]):
      revolute:  (R(â, Δ)(μ − p) + p,  q(â, Δ) ⊗ q)
      prismatic: (μ + Δ â,  q)
      static:    (μ, q)
  """
  a = safe_normalize(axis)
  shape = jnp.broadcast_shapes(
    means.shape[:-1],
    quats.shape[:-1],
    jnp.shape(joint_type),
    axis.shape[:-1],
    pivot.shape[:-1],
    jnp.shape(delta),
  )
  means = jnp.broadcast_to(means, shape + (3,))
  quats = jnp.broadcast_to(quats, shape + (4,))
  a = jnp.broadcast_to(a, shape + (3,))
  pivot = jnp.broadcast_to(pivot, shape + (3,))
  delta = jnp.broadcast_to(delta, shape)
  jt = jnp.broadcast_to(joint_type, shape)
  out_means, out_quats = means, quats  # static (and unknown codes): no motion
  for t in MOVING_TYPES:  # the types' selections are disjoint, so the order does not matter
    sel = jt == t
    # Feed zero motion to the branches that are not taken so none can produce NaN.
    m, q = JOINT_INFO[t].transform(means, quats, a, pivot, jnp.where(sel, delta, 0.0))
    out_means = jnp.where(sel[..., None], m, out_means)
    out_quats = jnp.where(sel[..., None], q, out_quats)
  return out_means, out_quats
