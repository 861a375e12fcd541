"""Part-level joint fit from member Gaussians: one axis, pivot and value per state.

Joint-map channels (docs/INTERFACES.md): 3-5 unit axis, 6-8 pivot, 9 theta (rad), 10 d
(normalized units), absolute from the closed configuration. Axis signs are used as predicted
(the training target fixes a sign per joint, and theta's sign is tied to it).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from artsplat_jax.geometry.joints import JM_AXIS, JM_D, JM_PIVOT, JM_THETA, JointType, joint_info
from artsplat_jax.infer.parts.datatypes import PartConfig

__all__ = ["JointFit", "fit_joint", "same_joint", "line_offset", "closed_positions", "unit_rows"]


@dataclasses.dataclass(frozen=True)
class JointFit:
  """One part's fitted joint (canonical normalized frame).

  axis [3] unit; pivot [3] the axis line's point closest to the origin (revolute; zeros for
  prismatic); values [S] weighted-median theta (rad) / d per state, NaN where the part has no
  Gaussian; axis_spread: weighted mean angle (deg) of the members' axes to `axis`;
  pivot_spread: weighted mean distance of the members' pivots from the axis line (revolute;
  0 for prismatic).
  """

  axis: np.ndarray
  pivot: np.ndarray
  values: np.ndarray
  axis_spread: float
  pivot_spread: float


def unit_rows(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
  """v [.., D] with each row scaled to unit length (rows shorter than eps: divided by eps)."""
  return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def _mean_axis(axes: np.ndarray, w: np.ndarray) -> np.ndarray:
  """Weighted mean direction; falls back to the principal direction if the mean cancels."""
  m = (axes * w[:, None]).sum(0)
  if np.linalg.norm(m) > 1e-6 * max(w.sum(), 1e-12):
    return unit_rows(m)
  scatter = (axes * w[:, None]).T @ axes
  return np.linalg.eigh(scatter)[1][:, -1]


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
  order = np.argsort(x)
  cw = np.cumsum(w[order])
  return float(x[order][np.searchsorted(cw, 0.5 * cw[-1])])


def fit_joint(jm, w, st, jtype, num_states) -> JointFit:
  """The part-level joint of member Gaussians.

  jm [N, 11] their joint-map rows; w [N] > 0 weights; st [N] birth states; jtype 1 | 2;
  num_states S.
  """
  axes = unit_rows(jm[:, JM_AXIS])
  axis = _mean_axis(axes, w)
  cosang = np.clip(axes @ axis, -1.0, 1.0)
  axis_spread = float(np.degrees(np.average(np.arccos(cosang), weights=w)))
  if jtype == JointType.REVOLUTE:
    piv = np.average(jm[:, JM_PIVOT], axis=0, weights=w)
    pivot = piv - (piv @ axis) * axis  # closest point of the line to the origin
    off = jm[:, JM_PIVOT] - pivot
    perp = off - (off @ axis)[:, None] * axis
    pivot_spread = float(np.average(np.linalg.norm(perp, axis=-1), weights=w))
  else:
    pivot = np.zeros(3)
    pivot_spread = 0.0
  chan = joint_info(jtype).value_channel
  # theta_bar / d_bar per state: the paper averages; we take the weighted median, which
  # equals the mean for clean parts but ignores the few Gaussians a neighbouring part lends
  # a cluster at its border (merged boundary voxels, assignment noise).
  values = np.full(num_states, np.nan)
  for s in range(num_states):
    sel = st == s
    if sel.any() and w[sel].sum() > 0:
      values[s] = _weighted_median(jm[sel, chan], w[sel])
  return JointFit(axis, pivot, values, axis_spread, pivot_spread)


def line_offset(axis, p, q) -> float:
  """Distance between the parallel lines through points p and q [3] along unit `axis` [3]
  (the part of q - p perpendicular to the axis)."""
  axis = np.asarray(axis, np.float64)
  d = np.asarray(q, np.float64) - np.asarray(p, np.float64)
  return float(np.linalg.norm(d - (d @ axis) * axis))


def same_joint(a, b, jtype, cfg: PartConfig) -> bool:
  """Do two fitted joints a, b = (axis, pivot) agree within cfg.merge_angle_deg (and, revolute,
  their axis lines within cfg.merge_distance)?"""
  cos = float(np.clip(a[0] @ b[0], -1, 1))
  if np.degrees(np.arccos(cos)) > cfg.merge_angle_deg:
    return False
  if jtype == JointType.PRISMATIC:
    return True
  return line_offset(a[0], a[1], b[1]) <= cfg.merge_distance


def closed_positions(pos, jm, jtype, axis, pivot):
  """Positions [N, 3] moved to the closed configuration (value 0) with the part-level joint
  (axis, pivot) and each Gaussian's own predicted value (jm [N, 11])."""
  if jtype == JointType.PRISMATIC:
    return pos - jm[:, JM_D, None] * axis
  ang = -jm[:, JM_THETA]
  k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
  r = pos - pivot
  kr, kkr = r @ k.T, r @ (k @ k).T
  return r + np.sin(ang)[:, None] * kr + (1 - np.cos(ang))[:, None] * kkr + pivot
