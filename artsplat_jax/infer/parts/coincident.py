"""Final merge of discovered parts whose joints coincide (one part that clustering or the motion
split cut in two; thresholds: `datatypes.COINCIDENT_*` / PartConfig.coincident_*)."""

from __future__ import annotations

import dataclasses

import numpy as np

from artsplat_jax.geometry.joints import JointType
from artsplat_jax.infer.parts.confidence import make_part
from artsplat_jax.infer.parts.datatypes import Part, PartConfig
from artsplat_jax.infer.parts.fitting import line_offset

__all__ = ["merge_coincident_parts"]


def _coincide(a: Part, b: Part, cfg: PartConfig) -> bool:
  """Do two parts describe one joint (type, axis, axis line, values; see COINCIDENT_*)?"""
  if a.joint_type != b.joint_type:
    return False
  cos = float(np.clip(np.dot(a.axis, b.axis), -1.0, 1.0))
  if np.degrees(np.arccos(cos)) > cfg.coincident_angle_deg:
    return False
  if a.joint_type == JointType.REVOLUTE:
    if line_offset(a.axis, a.pivot, b.pivot) > cfg.coincident_pivot:
      return False
  tol = cfg.coincident_value_rad if a.joint_type == JointType.REVOLUTE else cfg.coincident_value
  va, vb = np.asarray(a.values, np.float64), np.asarray(b.values, np.float64)
  both = np.isfinite(va) & np.isfinite(vb)
  if both.any():
    return float(np.abs(va[both] - vb[both]).max()) <= tol
  fa, fb = va[np.isfinite(va)], vb[np.isfinite(vb)]
  if not fa.size or not fb.size:
    return False
  return abs(float(np.median(fa)) - float(np.median(fb))) <= tol


def merge_coincident_parts(
  labels, parts, joint_map, weights, state, num_states, config: PartConfig = PartConfig()
):
  """Merge parts whose joints coincide (`_coincide`, thresholds in `config`) and refit them.

  Args:
    labels [M] int (0 base, k = parts[k-1]); parts: list[Part]; joint_map [M, 11];
    weights [M] > 0; state [M]; num_states S; config.
  Returns:
    (labels, parts) renumbered 1..P' in the original order (the merged part takes the place
    of its first member), unchanged if nothing coincides.
  """
  n = len(parts)
  root = list(range(n))

  def find(i):
    while root[i] != i:
      root[i] = root[root[i]]
      i = root[i]
    return i

  for i in range(n):
    for j in range(i + 1, n):
      if _coincide(parts[i], parts[j], config):
        root[find(j)] = find(i)
  groups: dict[int, list[int]] = {}
  for i in range(n):
    groups.setdefault(find(i), []).append(i)
  if len(groups) == n:
    return labels, parts
  labels = np.asarray(labels)
  new_labels = np.zeros_like(labels)
  new_parts = []
  m = labels.shape[0]
  for members in sorted(groups.values(), key=lambda g: g[0]):
    k = len(new_parts) + 1
    mem = np.flatnonzero(np.isin(labels, [parts[i].index for i in members]))
    if len(members) == 1:
      p = dataclasses.replace(parts[members[0]], index=k)
    else:
      sup = np.array([parts[i].support for i in members], np.float64)
      prob = float(
        np.sum(sup * [parts[i].diagnostics["cluster_probability"] for i in members]) / sup.sum()
      )
      p = make_part(
        k, parts[members[0]].joint_type, mem, prob, joint_map, weights, state, num_states, m, config
      )
      p.diagnostics["merged_from"] = len(members)
    new_labels[mem] = k
    new_parts.append(p)
  return new_labels.astype(labels.dtype), new_parts
