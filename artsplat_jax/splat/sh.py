"""Real spherical harmonics (degrees 0-4) in the 3DGS / gsplat basis and signs, and SH -> colour.

The basis is evaluated at unit view directions in **world** space (Gaussian centre minus camera
centre). Coefficient k of an `sh [N, K, 3]` array multiplies basis function k, K = (d + 1)^2.
"""

from __future__ import annotations

import jax.numpy as jnp

# Constants of the real SH basis (orthonormal on the unit sphere). Signs follow 3DGS/gsplat,
# which differ from some textbook tables by a factor (-1)^m on odd m.
_C0 = 0.28209479177387814
_C1 = 0.4886025119029199
_C2 = (
  1.0925484305920792,
  -1.0925484305920792,
  0.31539156525252005,
  -1.0925484305920792,
  0.5462742152960396,
)
_C3 = (
  -0.5900435899266435,
  2.890611442640554,
  -0.4570457994644658,
  0.3731763325901154,
  -0.4570457994644658,
  1.445305721320277,
  -0.5900435899266435,
)

MAX_SH_DEGREE = 4


def num_sh_coeffs(degree: int) -> int:
  """Number of SH coefficients per channel for a degree: (degree + 1)^2."""
  return (degree + 1) ** 2


def sh_degree_from_coeffs(k: int) -> int:
  """Inverse of `num_sh_coeffs`; raises ValueError unless k is 1, 4, 9, 16 or 25."""
  for d in range(MAX_SH_DEGREE + 1):
    if num_sh_coeffs(d) == k:
      return d
  raise ValueError(
    f"splat.sh: sh has K={k} coefficients per channel; expected one of "
    f"1, 4, 9, 16, 25 (degree 0..{MAX_SH_DEGREE})"
  )


def sh_basis(dirs: jnp.ndarray, degree: int) -> jnp.ndarray:
  """Real SH basis at unit directions.

  Args:
    dirs: [..., 3] unit vectors (x, y, z); not renormalised here.
    degree: 0..4 (static).
  Returns:
    [..., (degree + 1)^2] basis values, index order as in gsplat / 3DGS.
  """
  if not 0 <= degree <= MAX_SH_DEGREE:
    raise ValueError(f"splat.sh.sh_basis: degree={degree} outside 0..{MAX_SH_DEGREE}")
  x, y, z = dirs[..., 0], dirs[..., 1], dirs[..., 2]
  out = [jnp.full_like(x, _C0)]
  if degree >= 1:
    out += [-_C1 * y, _C1 * z, -_C1 * x]
  if degree >= 2:
    xx, yy, zz = x * x, y * y, z * z
    out += [
      _C2[0] * x * y,
      _C2[1] * y * z,
      _C2[2] * (2.0 * zz - xx - yy),
      _C2[3] * x * z,
      _C2[4] * (xx - yy),
    ]
  if degree >= 3:
    out += [
      _C3[0] * y * (3.0 * xx - yy),
      _C3[1] * x * y * z,
      _C3[2] * y * (4.0 * zz - xx - yy),
      _C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy),
      _C3[4] * x * (4.0 * zz - xx - yy),
      _C3[5] * z * (xx - yy),
      _C3[6] * x * (xx - 3.0 * yy),
    ]
  if degree >= 4:
    # gsplat's recurrence form (sectoral terms built from cos/sin multiples), valid for
    # unit directions; the z-polynomials already assume x^2 + y^2 + z^2 = 1.
    c1, s1 = xx - yy, 2.0 * x * y
    c2, s2 = x * c1 - y * s1, x * s1 + y * c1
    c3, s3 = x * c2 - y * s2, x * s2 + y * c2
    p6 = 0.9461746957575601 * zz - 0.3153915652525201
    p12 = z * (1.865881662950577 * zz - 1.119528997770346)
    d_ = z * (-4.683325804901025 * zz + 2.007139630671868)
    e_ = 3.31161143515146 * zz - 0.47308734787878
    f_ = -1.770130769779931 * z
    out += [
      0.6258357354491763 * s3,
      f_ * s2,
      e_ * s1,
      d_ * y,
      1.984313483298443 * z * p12 - 1.006230589874905 * p6,
      d_ * x,
      e_ * c1,
      f_ * c2,
      0.6258357354491763 * c3,
    ]
  return jnp.stack(out, axis=-1)


def sh_to_color(sh: jnp.ndarray, dirs: jnp.ndarray, degree: int | None = None) -> jnp.ndarray:
  """Colour of each Gaussian seen along `dirs`: SH sum + 0.5, clamped at 0 (not above).

  Args:
    sh: [N, K, C] coefficients (C channels, usually 3).
    dirs: [N, 3] unit view directions (world frame, from the camera centre to the Gaussian).
    degree: degree to evaluate (<= the stored one); default: the stored degree.
  Returns:
    [N, C] colours; the gradient is zero where the clamp is active (as gsplat / INRIA).
  """
  stored = sh_degree_from_coeffs(sh.shape[-2])
  degree = stored if degree is None else degree
  if degree > stored:
    raise ValueError(f"splat.sh.sh_to_color: sh_degree={degree} > stored degree {stored}")
  basis = sh_basis(dirs, degree).astype(sh.dtype)  # [N, k]
  k = num_sh_coeffs(degree)
  rgb = jnp.einsum("nk,nkc->nc", basis, sh[:, :k, :])
  return jnp.maximum(rgb + 0.5, 0.0)
