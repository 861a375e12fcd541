"""The articulation transform of the paper (Eq. 4), applied per Gaussian.

Joint types: 0 static, 1 revolute, 2 prismatic. Frames: means, axis and pivot in one common
world frame (the canonical normalized frame in this project); delta is an angle in radians
(revolute) or a displacement in the units of `means` (prismatic).
"""

import jax.numpy as jnp

from artsplat_jax.geometry._safe import safe_normalize
from artsplat_jax.geometry.quaternion import quat_from_axis_angle, quat_multiply
from artsplat_jax.geometry.rotation import rodrigues

STATIC, REVOLUTE, PRISMATIC = 0, 1, 2


def articulate(means, quats, joint_type, axis, pivot, delta):
  """Move Gaussians rigidly by their joint.

  Args:
    means: [..., 3] Gaussian centres.
    quats: [..., 4] Gaussian rotations, wxyz.
    joint_type: [...] int, 0 static / 1 revolute / 2 prismatic.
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
  is_rev = jt == REVOLUTE
  is_pri = jt == PRISMATIC
  # Feed zero motion to the branch that is not taken so neither branch can produce NaN.
  d_rev = jnp.where(is_rev, delta, 0.0)
  d_pri = jnp.where(is_pri, delta, 0.0)
  R = rodrigues(a, d_rev)
  rev_means = jnp.einsum("...ij,...j->...i", R, means - pivot) + pivot
  rev_quats = quat_multiply(quat_from_axis_angle(a, d_rev), quats)
  pri_means = means + d_pri[..., None] * a
  out_means = jnp.where(
    is_rev[..., None], rev_means, jnp.where(is_pri[..., None], pri_means, means)
  )
  out_quats = jnp.where(is_rev[..., None], rev_quats, quats)
  return out_means, out_quats
