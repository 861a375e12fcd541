"""3D lines (joint axes): Plücker coordinates, point-line and line-line distances, axis angles.

A line is (origin/pivot p [..., 3], direction a [..., 3]); directions need not be unit, they are
normalized inside. Distances are in the units of the inputs (normalized scene units in this
project). All functions are finite with finite gradients at zero-length axes and coincident
points.
"""

import jax.numpy as jnp

from artsplat_jax.geometry._safe import EPS2, safe_norm, safe_normalize


def plucker(axis, pivot):
  """Plücker coordinates (â, â × p) of the line through pivot [..., 3] along axis [..., 3].

  -> [..., 6]. Invariant to sliding p along the line; the moment flips sign with â.
  """
  a = safe_normalize(axis)
  return jnp.concatenate([a, jnp.cross(a, pivot)], axis=-1)


def closest_point_on_line(point, pivot, axis):
  """The point of the line (pivot, axis) closest to `point` (all [..., 3]) -> [..., 3].

  With point = 0 this is the project's canonical pivot of an axis line.
  """
  a = safe_normalize(axis)
  return pivot + jnp.sum((point - pivot) * a, axis=-1, keepdims=True) * a


def perpendicular_distance(p, p_star, a_star):
  """The paper's d_perp: distance of point p [..., 3] from the line (p_star, a_star). -> [...].

  = |(p − p*) × â*|; unchanged when p (or p*) slides along â*.
  """
  return safe_norm(jnp.cross(p - p_star, safe_normalize(a_star)))


def axis_angle_error_deg(a, b):
  """Sign-invariant angle between directions a, b [..., 3], in degrees, in [0, 90]. -> [...].

  atan2(|â × b̂|, |â · b̂|) rather than arccos: accurate near 0° and with a finite gradient
  everywhere (arccos' derivative is infinite at 1). Zero vectors give 0.
  """
  ua, ub = safe_normalize(a), safe_normalize(b)
  y = safe_norm(jnp.cross(ua, ub))
  x = jnp.abs(jnp.sum(ua * ub, axis=-1))
  both0 = (y <= 0) & (x <= 0)
  x = jnp.where(both0, 1.0, x)
  return jnp.degrees(jnp.arctan2(y, x))


def line_distance(o1, a1, o2, a2, parallel_eps=1e-6):
  """Shortest distance between the infinite lines (o1, a1) and (o2, a2), all [..., 3]. -> [...].

  Non-parallel: |(o2 − o1) · (â1 × â2)| / |â1 × â2|. When |â1 × â2| < parallel_eps the lines
  are treated as parallel and the distance is that of o2 from line 1, |(o2 − o1) × â1| (the
  fallback of ArtGS/DTA/ScrewSplat). Symmetric in the two lines; 0 for intersecting lines.
  """
  u1, u2 = safe_normalize(a1), safe_normalize(a2)
  n = jnp.cross(u1, u2)
  nn2 = jnp.sum(n * n, axis=-1)
  skew_ok = nn2 > parallel_eps**2
  d = o2 - o1
  nn = jnp.sqrt(jnp.where(skew_ok, nn2, 1.0))
  skew_dist = jnp.abs(jnp.sum(d * n, axis=-1)) / nn
  # For the parallel fallback use the mean direction (sign-aligned) so the result is symmetric.
  sgn = jnp.where(jnp.sum(u1 * u2, axis=-1, keepdims=True) < 0, -1.0, 1.0)
  um = safe_normalize(u1 + sgn * u2)
  um = jnp.where(jnp.sum(um * um, -1, keepdims=True) > EPS2, um, u1)
  par_dist = safe_norm(jnp.cross(d, um))
  return jnp.where(skew_ok, skew_dist, par_dist)
