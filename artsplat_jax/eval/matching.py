"""Hungarian matching of predicted parts to ground-truth parts (counts may differ).

Cost of a (pred, gt) pair = Ang (deg) + 10 * Pos (revolute) + state error (the ArtGS score):
the mean over observed states of |theta_pred - theta_gt| in degrees (revolute) or
10 * |d_pred - d_gt| (prismatic), when both sides carry per-state values. The state term is what
tells apart parts that share one axis (a column of drawers). Pairs of different joint types are
not allowed. Unmatched GT parts are failures scored
with fixed penalties (`UNMATCHED_ANG`, `UNMATCHED_POS`); unmatched predictions are counted.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import linear_sum_assignment

from artsplat_jax.eval.metrics import axis_angle_deg, axis_position
from artsplat_jax.geometry.joints import JointType, joint_info

__all__ = ["JointSpec", "Matching", "match_parts", "UNMATCHED_ANG", "UNMATCHED_POS"]

UNMATCHED_ANG = 90.0  # degrees: the worst possible sign-invariant axis angle
UNMATCHED_POS = 1.0  # normalized units: the scale of the scene (mean object distance = 1)
_FORBIDDEN = 1e6


@dataclasses.dataclass(frozen=True)
class JointSpec:
  """A joint for matching: type (`JointType`: 1 revolute / 2 prismatic), axis [3], pivot [3] (revolute),
  optional values [S] (theta rad / d per observed state; NaN = unknown)."""

  joint_type: int
  axis: np.ndarray
  pivot: np.ndarray
  values: np.ndarray | None = None


@dataclasses.dataclass
class Matching:
  """pairs: list of (pred index, gt index); ang/pos: per GT part (penalties if unmatched);
  unmatched_gt / unmatched_pred: indices; cost [P, G] used."""

  pairs: list
  ang: np.ndarray
  pos: np.ndarray
  unmatched_gt: list
  unmatched_pred: list
  cost: np.ndarray


def pair_errors(pred: JointSpec, gt: JointSpec) -> tuple[float, float]:
  """(Ang deg, Pos) of one pair; Pos = 0 for prismatic GT joints (not scored)."""
  ang = axis_angle_deg(pred.axis, gt.axis)
  scored = joint_info(gt.joint_type).has_pivot
  pos = axis_position(pred.pivot, pred.axis, gt.pivot, gt.axis) if scored else 0.0
  return ang, pos


def state_error(pred: JointSpec, gt: JointSpec) -> float:
  """Mean |value difference| over states known on both sides (deg / 10 x normalized units)."""
  if pred.values is None or gt.values is None:
    return 0.0
  a, b = np.asarray(pred.values, float), np.asarray(gt.values, float)
  ok = np.isfinite(a) & np.isfinite(b)
  if not ok.any():
    return 0.0
  d = np.abs(a[ok] - b[ok])
  return float(np.mean(np.degrees(d) if gt.joint_type == JointType.REVOLUTE else 10.0 * d))


def match_parts(preds: list, gts: list) -> Matching:
  """Match predicted joints to GT joints minimising sum(Ang + 10 Pos + state error)."""
  p, g = len(preds), len(gts)
  cost = np.full((p, g), _FORBIDDEN)
  errs = {}
  for i, a in enumerate(preds):
    for j, b in enumerate(gts):
      if a.joint_type != b.joint_type:
        continue
      ang, pos = pair_errors(a, b)
      errs[i, j] = (ang, pos)
      cost[i, j] = ang + 10.0 * pos + state_error(a, b)
  pairs = []
  if p and g:
    rows, cols = linear_sum_assignment(cost)
    pairs = [(int(r), int(c)) for r, c in zip(rows, cols) if cost[r, c] < _FORBIDDEN]
  ang = np.full(g, UNMATCHED_ANG)
  pos = np.array([UNMATCHED_POS if joint_info(b.joint_type).has_pivot else 0.0 for b in gts])
  for i, j in pairs:
    ang[j], pos[j] = errs[i, j]
  matched_g = {j for _, j in pairs}
  matched_p = {i for i, _ in pairs}
  return Matching(
    pairs=pairs,
    ang=ang,
    pos=pos,
    unmatched_gt=[j for j in range(g) if j not in matched_g],
    unmatched_pred=[i for i in range(p) if i not in matched_p],
    cost=cost,
  )
