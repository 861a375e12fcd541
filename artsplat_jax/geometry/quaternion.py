"""Quaternions in (w, x, y, z) order (scalar first), Hamilton convention.

This order is the project's single convention (the paper's q(a, θ) = (cos θ/2, sin θ/2 · a), gsplat
and the 3DGS PLY layout agree). VGGT's pose encoding and AnySplat's raw Gaussian channels store
(x, y, z, w); convert at their boundary with `xyzw_to_wxyz` / `wxyz_to_xyzw` and nowhere else.
All functions accept any leading batch dimensions.
"""

import jax.numpy as jnp

from artsplat_jax.geometry._safe import EPS2, is_nonzero, safe_normalize, safe_sqrt


def xyzw_to_wxyz(q):
  """Reorder [..., 4] (x, y, z, w) -> (w, x, y, z)."""
  return jnp.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def wxyz_to_xyzw(q):
  """Reorder [..., 4] (w, x, y, z) -> (x, y, z, w)."""
  return jnp.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def quat_multiply(q1, q2):
  """Hamilton product q1 ⊗ q2 of [..., 4] wxyz quaternions (broadcasting). -> [..., 4].

  As rotations, q1 ⊗ q2 applies q2 first, then q1 (R(q1 ⊗ q2) = R(q1) R(q2)).
  """
  w1, x1, y1, z1 = (q1[..., i] for i in range(4))
  w2, x2, y2, z2 = (q2[..., i] for i in range(4))
  return jnp.stack(
    [
      w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
      w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
      w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
      w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ],
    axis=-1,
  )


def quat_conjugate(q):
  """Conjugate (w, -x, -y, -z) of [..., 4] wxyz; the inverse rotation for a unit quaternion."""
  return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_normalize(q):
  """Unit quaternion q / |q| of [..., 4]; the identity (1, 0, 0, 0) for q = 0 (finite gradient)."""
  n = safe_normalize(q)
  ident = jnp.zeros_like(q).at[..., 0].set(1.0)
  return jnp.where(is_nonzero(q)[..., None], n, ident)


def quat_from_axis_angle(axis, angle):
  """q(â, θ) = (cos θ/2, sin θ/2 · â) for axis [..., 3] (any length) and angle [...] in radians.

  The axis is normalized inside; a zero-length axis gives the identity for every angle.
  -> [..., 4] wxyz, unit norm.
  """
  a = safe_normalize(axis)
  half = 0.5 * jnp.where(is_nonzero(axis), angle, 0.0)
  return jnp.concatenate([jnp.cos(half)[..., None], jnp.sin(half)[..., None] * a], axis=-1)


def quat_to_rotmat(q):
  """Rotation matrix [..., 3, 3] of a wxyz quaternion [..., 4] (need not be unit).

  Uses s = 2 / |q|², the form VGGT uses for its unnormalized camera quaternions, so
  R(c q) = R(q) for any c != 0. q = 0 maps to the identity.
  """
  w, x, y, z = (q[..., i] for i in range(4))
  n2 = jnp.sum(q * q, axis=-1)
  ok = n2 > EPS2
  s = jnp.where(ok, 2.0 / jnp.where(ok, n2, 1.0), 0.0)
  r00 = 1 - s * (y * y + z * z)
  r01 = s * (x * y - z * w)
  r02 = s * (x * z + y * w)
  r10 = s * (x * y + z * w)
  r11 = 1 - s * (x * x + z * z)
  r12 = s * (y * z - x * w)
  r20 = s * (x * z - y * w)
  r21 = s * (y * z + x * w)
  r22 = 1 - s * (x * x + y * y)
  return jnp.stack(
    [
      jnp.stack([r00, r01, r02], -1),
      jnp.stack([r10, r11, r12], -1),
      jnp.stack([r20, r21, r22], -1),
    ],
    -2,
  )


def rotmat_to_quat(R):
  """Unit wxyz quaternion [..., 4] of a rotation matrix [..., 3, 3], standardized to w >= 0.

  The "largest candidate" method: four candidate quaternions are built, each well conditioned
  when its own component is large, and the one with the largest |component| is kept. This stays
  accurate near 180°, where the trace-based formula divides by ~0.
  """
  m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
  m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
  m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
  q_abs = safe_sqrt(
    jnp.stack(
      [
        1.0 + m00 + m11 + m22,
        1.0 + m00 - m11 - m22,
        1.0 - m00 + m11 - m22,
        1.0 - m00 - m11 + m22,
      ],
      axis=-1,
    )
  )
  # Row k is 2|q_k| times the quaternion, expressed from the matrix entries.
  cands = jnp.stack(
    [
      jnp.stack([q_abs[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01], -1),
      jnp.stack([m21 - m12, q_abs[..., 1] ** 2, m10 + m01, m02 + m20], -1),
      jnp.stack([m02 - m20, m10 + m01, q_abs[..., 2] ** 2, m12 + m21], -1),
      jnp.stack([m10 - m01, m20 + m02, m21 + m12, q_abs[..., 3] ** 2], -1),
    ],
    axis=-2,
  )
  cands = cands / (2.0 * jnp.maximum(q_abs[..., None], 0.1))
  pick = jnp.argmax(q_abs, axis=-1)
  onehot = (jnp.arange(4) == pick[..., None]).astype(R.dtype)
  q = jnp.sum(cands * onehot[..., None], axis=-2)
  q = jnp.where(q[..., :1] < 0, -q, q)
  return quat_normalize(q)
