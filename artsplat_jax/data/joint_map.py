"""Ground-truth joint tables and the 11-channel per-pixel joint map (paper App. B; numpy).

Channels (`geometry.joints`, JM_*): 0-2 one-hot type (static, revolute, prismatic), 3-5 unit axis,
6-8 pivot, 9 θ (rad), 10 d (normalized units); θ and d are measured from the lower limit. Static pixels get
[1, 0, 0] and zeros; background pixels are all zero (and invalid in the mask).

Joint tables have K = max_parts + 1 rows: row 0 the static base, row k part k, unused rows zero
with part_valid False. Frames are whatever the inputs are in; `canonicalize_joints` maps the
renderer's normalized frame to the canonical frame of image 0 divided by r̄.
"""

from __future__ import annotations

import numpy as np

from artsplat_jax import geometry
from artsplat_jax.geometry.joints import (
  JM_AXIS,
  JM_CHANNELS,
  JM_PIVOT,
  JM_TYPE,
  JOINT_INFO,
  LENGTH_TYPES,
  MOVING_TYPES,
  JointType,
)

DEFAULT_MAX_PARTS = 7  # K = 8 rows


def joint_table(joint_types, axes, pivots, max_parts: int = DEFAULT_MAX_PARTS):
  """Pad an object's J joints into K = max_parts + 1 rows.

  joint_types [J] int (1|2), axes [J, 3], pivots [J, 3] (any common frame).
  Returns (joint_type [K] int32, joint_axis [K, 3] f32, joint_pivot [K, 3] f32, part_valid [K]).
  """
  jt = np.asarray(joint_types, np.int32).reshape(-1)
  J = len(jt)
  if J > max_parts:
    raise ValueError(f"joint_table: object has {J} joints but max_parts is {max_parts}")
  K = max_parts + 1
  t = np.zeros(K, np.int32)
  a = np.zeros((K, 3), np.float32)
  p = np.zeros((K, 3), np.float32)
  v = np.zeros(K, bool)
  v[: J + 1] = True
  t[1 : J + 1] = jt
  if J:
    a[1 : J + 1] = np.asarray(axes, np.float32).reshape(J, 3)
    p[1 : J + 1] = np.asarray(pivots, np.float32).reshape(J, 3)
  return t, a, p, v


def canonicalize_joints(joint_type, axis, pivot, extri0, rbar):
  """Axes/pivots [K, 3] from world to the canonical frame (camera extri0 [3, 4], / rbar).

  The pivot becomes the point of the axis line closest to the canonical origin; rows with
  joint_type 0 (base / padding) stay zero. -> (axis' [K, 3], pivot' [K, 3]) float32.
  """
  R = np.asarray(extri0, np.float64)[:3, :3]
  t = np.asarray(extri0, np.float64)[:3, 3]
  a = np.asarray(axis, np.float64) @ R.T
  p = (np.asarray(pivot, np.float64) @ R.T + t) / float(rbar)
  p = np.asarray(geometry.closest_point_on_line(np.zeros_like(p), p, a), np.float64)
  moving = (np.asarray(joint_type) != JointType.STATIC)[:, None]
  return (np.where(moving, a, 0.0).astype(np.float32), np.where(moving, p, 0.0).astype(np.float32))


def joint_value_table(values, joint_type, rbar, max_parts: int = DEFAULT_MAX_PARTS):
  """values [S, J] (θ rad / d in world units, from the lower limit) -> [S, K] with d / rbar."""
  v = np.asarray(values, np.float64)
  S, J = v.shape
  out = np.zeros((S, max_parts + 1), np.float32)
  jt = np.asarray(joint_type)[1 : J + 1]
  scale = np.where(np.isin(jt, LENGTH_TYPES), 1.0 / float(rbar), 1.0)
  out[:, 1 : J + 1] = v * scale[None]
  return out


def joint_map(part, joint_type, joint_axis, joint_pivot, joint_value):
  """Per-pixel joint map.

  part [..., H, W] int (-1 bg, 0 base, k part k); joint_type [K]; joint_axis/pivot [K, 3];
  joint_value [K] (this frame's state). -> [..., H, W, 11] float32.
  """
  part = np.asarray(part)
  K = len(joint_type)
  if part.size and part.max() >= K:
    raise ValueError(f"joint_map: part label {part.max()} >= K = {K} joint rows")
  jt = np.asarray(joint_type)
  table = np.zeros((K + 1, JM_CHANNELS), np.float32)  # row K = background
  table[np.arange(K), JM_TYPE.start + jt] = 1.0
  table[:K, JM_AXIS] = joint_axis
  table[:K, JM_PIVOT] = joint_pivot
  val = np.asarray(joint_value, np.float32)
  for t in MOVING_TYPES:
    table[:K, JOINT_INFO[t].value_channel] = np.where(jt == t, val, 0.0)
  idx = np.where(part < 0, K, part)
  return table[idx]
