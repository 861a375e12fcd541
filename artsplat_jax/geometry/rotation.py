"""Axis-angle rotations (Rodrigues' formula). Right-handed: positive angle = counter-clockwise
looking down the axis towards its origin. Angles in radians; any leading batch dimensions."""

import jax.numpy as jnp

from artsplat_jax.geometry._safe import is_nonzero, safe_norm, safe_normalize


def skew(v):
  """Cross-product matrix [v]_x [..., 3, 3] of v [..., 3], so that [v]_x w = v × w."""
  x, y, z = v[..., 0], v[..., 1], v[..., 2]
  o = jnp.zeros_like(x)
  return jnp.stack(
    [
      jnp.stack([o, -z, y], -1),
      jnp.stack([z, o, -x], -1),
      jnp.stack([-y, x, o], -1),
    ],
    -2,
  )


def rodrigues(axis, angle):
  """R(â, θ) = I + sin θ [â]_x + (1 − cos θ) [â]_x², the paper's rotation, -> [..., 3, 3].

  axis [..., 3] is normalized inside (a zero axis gives I); angle [...] radians.
  """
  a = safe_normalize(axis)
  theta = jnp.where(is_nonzero(axis), angle, 0.0)
  K = skew(a)
  s = jnp.sin(theta)[..., None, None]
  c = (1.0 - jnp.cos(theta))[..., None, None]
  eye = jnp.eye(3, dtype=K.dtype)
  return eye + s * K + c * (K @ K)


def rotation_angle(Ra, Rb):
  """Geodesic angle (radians, in [0, π]) of the relative rotation Ra Rbᵀ; [..., 3, 3] -> [...].

  atan2(|vee(R − Rᵀ)| / 2, (tr R − 1) / 2) instead of arccos((tr R − 1) / 2): exact near 0 and
  π, where arccos loses precision and has an infinite derivative; the gradient is finite at
  Ra = Rb (0 there, by the safe norm).
  """
  R = Ra @ jnp.swapaxes(Rb, -1, -2)
  cos = (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0) / 2.0
  w = jnp.stack(
    [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
  )
  return jnp.arctan2(safe_norm(w) / 2.0, cos)
