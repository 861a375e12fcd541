"""EWA projection of 3D Gaussians to screen-space conics (gsplat v1.4/1.5 "fully fused" semantics).

Frames and units: means in world units; `viewmat` maps world -> camera (OpenCV: +x right,
+y down, +z forward); `K` in pixels; pixel (row i, col j) has its centre at (j + 0.5, i + 0.5).
All outputs are per Gaussian for one camera. Plain jnp, differentiated by autodiff (the per-
Gaussian cost is tiny next to compositing). Culled Gaussians get `valid = False` and finite,
harmless placeholder values (and zero, finite gradients), never NaN.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

ALPHA_THRESHOLD = 1.0 / 255.0  # gsplat / INRIA: skip a pair whose alpha is below this
GAUSSIAN_EXTEND = 3.33  # sigma extent cap of the screen box (gsplat >= 1.5)
MIN_COMPENSATION = 0.005  # floor of the antialiasing opacity compensation
# Low-pass dilation added to the 2D covariance, px^2: gsplat's default, what AnySplat trained
# with (so what predicted Gaussians expect). The one default of every rasterizer entry point.
EPS2D = 0.3
# The Jacobian's view directions are clipped to the field of view widened by this fraction of
# the half-FOV tangent on each side (gsplat; the native twin's kClampMargin).
CLAMP_MARGIN = 0.3


class Projected(NamedTuple):
  """Per-Gaussian screen-space quantities for one camera (all [N, ...])."""

  means2d: jnp.ndarray  # [N, 2] pixel coordinates (x = column, y = row), unclamped
  conics: jnp.ndarray  # [N, 3] inverse of the dilated 2D covariance (a, b, c) = (xx, xy, yy)
  depths: jnp.ndarray  # [N] camera-space z (sort key and the "D" feature)
  opacities: (
    jnp.ndarray
  )  # [N] compositing opacity (x compensation in antialiased mode), 0 if culled
  radii: (
    jnp.ndarray
  )  # [N, 2] int32 screen half-extents (x, y) of the opacity-aware box; 0 if culled
  valid: jnp.ndarray  # [N] bool


def _quat_to_rotmat(q: jnp.ndarray) -> jnp.ndarray:
  """[..., 4] (w, x, y, z), normalised here (zero quaternion -> identity) -> [..., 3, 3]."""
  n2 = jnp.sum(q * q, axis=-1, keepdims=True)
  ok = n2 > 1e-24
  # Double-where so the gradient at q = 0 is 0 rather than NaN.
  q_safe = jnp.where(ok, q, jnp.array([1.0, 0.0, 0.0, 0.0], q.dtype))
  q = q_safe * jax.lax.rsqrt(jnp.where(ok, n2, 1.0))
  w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
  r = jnp.stack(
    [
      1 - 2 * (y * y + z * z),
      2 * (x * y - w * z),
      2 * (x * z + w * y),
      2 * (x * y + w * z),
      1 - 2 * (x * x + z * z),
      2 * (y * z - w * x),
      2 * (x * z - w * y),
      2 * (y * z + w * x),
      1 - 2 * (x * x + y * y),
    ],
    axis=-1,
  )
  return r.reshape(q.shape[:-1] + (3, 3))


def covariance_3d(quats: jnp.ndarray, scales: jnp.ndarray) -> jnp.ndarray:
  """World covariance R diag(s^2) R^T from quats [N, 4] (w, x, y, z) and std devs [N, 3]."""
  m = _quat_to_rotmat(quats) * scales[..., None, :]
  return m @ jnp.swapaxes(m, -1, -2)


def project_gaussians(
  means: jnp.ndarray,
  quats: jnp.ndarray,
  scales: jnp.ndarray,
  opacities: jnp.ndarray,
  viewmat: jnp.ndarray,
  K: jnp.ndarray,
  width: int,
  height: int,
  *,
  near: float = 0.01,
  far: float = 1e10,
  eps2d: float = EPS2D,
  antialiased: bool = False,
) -> Projected:
  """Project Gaussians into one pinhole camera.

  Args:
    means [N, 3] world; quats [N, 4] (w, x, y, z) any norm; scales [N, 3] std devs;
    opacities [N] in [0, 1]; viewmat [4, 4] world -> camera; K [3, 3] pixels.
    width, height: image size in pixels (static).
    near, far: camera-z culling planes; eps2d: low-pass dilation in px^2 added to the 2D
    covariance; antialiased: multiply opacity by sqrt(det(Sigma2D) / det(Sigma2D + eps2d I))
    (gsplat's "antialiased" mode).
  Returns:
    `Projected`. Screen boxes are opacity-aware (StopThePop/gsplat 1.5): the half-extent per axis
    is sqrt(2 ln(255 o)) standard deviations (<= 3.33), so every pixel whose alpha reaches 1/255
    lies inside the box and tile binning never drops a contributing pair.
  """
  dtype = means.dtype
  r_v, t_v = viewmat[:3, :3], viewmat[:3, 3]
  t = means @ r_v.T + t_v  # [N, 3] camera frame
  cov_c = r_v @ covariance_3d(quats, scales) @ r_v.T  # [N, 3, 3]
  tz = t[:, 2]
  in_depth = (tz >= near) & (tz <= far)
  tz_s = jnp.where(in_depth, tz, 1.0)  # safe divisor; culled entries are masked below
  fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]

  # EWA Jacobian with the direction clamped to 1.3x the field of view (gsplat/INRIA), which
  # keeps far-off-screen splats from blowing up; the clamped component gets no gradient.
  tanx, tany = 0.5 * width / fx, 0.5 * height / fy
  m = CLAMP_MARGIN
  xz = jnp.clip(t[:, 0] / tz_s, -(cx / fx + m * tanx), (width - cx) / fx + m * tanx)
  yz = jnp.clip(t[:, 1] / tz_s, -(cy / fy + m * tany), (height - cy) / fy + m * tany)
  zero = jnp.zeros_like(tz_s)
  jac = jnp.stack(
    [
      jnp.stack([fx / tz_s, zero, -fx * xz / tz_s], -1),
      jnp.stack([zero, fy / tz_s, -fy * yz / tz_s], -1),
    ],
    axis=-2,
  )  # [N, 2, 3]
  cov2 = jac @ cov_c @ jnp.swapaxes(jac, -1, -2)  # [N, 2, 2]
  sxx, sxy, syy = cov2[:, 0, 0], 0.5 * (cov2[:, 0, 1] + cov2[:, 1, 0]), cov2[:, 1, 1]
  det_raw = sxx * syy - sxy * sxy
  sxx, syy = sxx + eps2d, syy + eps2d
  det = sxx * syy - sxy * sxy

  valid = in_depth & (det > 0)
  det_s = jnp.where(valid, det, 1.0)
  conics = jnp.stack([syy / det_s, -sxy / det_s, sxx / det_s], -1)
  means2d = jnp.stack([fx * t[:, 0] / tz_s + cx, fy * t[:, 1] / tz_s + cy], -1)

  opac = opacities.astype(dtype)
  if antialiased:
    ratio = jnp.where(valid, det_raw / det_s, 1.0)
    opac = opac * jnp.sqrt(jnp.maximum(ratio, MIN_COMPENSATION**2))

  # Opacity-aware extent (non-differentiable integers). A tiny relative margin guards against
  # float rounding at the 1/255 boundary; it only ever adds pairs, never removes one.
  o_sg = jax.lax.stop_gradient(opac)
  valid = valid & (o_sg >= ALPHA_THRESHOLD)
  log_term = jnp.log(jnp.maximum(o_sg, ALPHA_THRESHOLD) / ALPHA_THRESHOLD)
  extend = jnp.minimum(GAUSSIAN_EXTEND, jnp.sqrt(2.0 * log_term)) * (1.0 + 1e-4) + 1e-4
  sxx_sg, syy_sg = jax.lax.stop_gradient(sxx), jax.lax.stop_gradient(syy)
  big = 1e7  # radii beyond this cover any image; keeps the int cast finite
  rx = jnp.ceil(jnp.minimum(extend * jnp.sqrt(jnp.maximum(sxx_sg, 0.0)), big))
  ry = jnp.ceil(jnp.minimum(extend * jnp.sqrt(jnp.maximum(syy_sg, 0.0)), big))
  m2 = jax.lax.stop_gradient(means2d)
  on_screen = (
    (m2[:, 0] + rx > 0) & (m2[:, 0] - rx < width) & (m2[:, 1] + ry > 0) & (m2[:, 1] - ry < height)
  )
  valid = valid & on_screen & jnp.all(jnp.isfinite(m2), axis=-1)
  radii = jnp.where(valid[:, None], jnp.stack([rx, ry], -1), 0.0).astype(jnp.int32)

  return Projected(
    means2d=jnp.where(valid[:, None], means2d, 0.0),
    conics=jnp.where(valid[:, None], conics, 0.0),
    depths=jnp.where(valid, tz, 0.0),
    opacities=jnp.where(valid, opac, 0.0),
    radii=radii,
    valid=valid,
  )


def camera_center(viewmat: jnp.ndarray) -> jnp.ndarray:
  """World position of the camera centre, -R^T t, from a [4, 4] world -> camera matrix."""
  return -viewmat[:3, :3].T @ viewmat[:3, 3]


def view_directions(means: jnp.ndarray, viewmat: jnp.ndarray) -> jnp.ndarray:
  """Unit world-space directions camera centre -> Gaussian, [N, 3] (zero vector -> +z)."""
  d = means - camera_center(viewmat)
  n2 = jnp.sum(d * d, axis=-1, keepdims=True)
  ok = n2 > 1e-30
  d_safe = jnp.where(ok, d, jnp.array([0.0, 0.0, 1.0], d.dtype))
  return d_safe * jax.lax.rsqrt(jnp.where(ok, n2, 1.0))
