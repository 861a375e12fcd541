"""Joint semantics, owned here: the joint-type codes, the joint-map channel layout and one row
per joint type (name, value channel, unit, URDF type, transform).

Everything that branches on a joint type or slices a joint map imports from this module (it sits
in `geometry`, the bottom layer, so every package may). `JointType` is an `IntEnum`: its members
compare equal to the ints 0/1/2 stored in datasets, checkpoints' batches and JSON files, and work
inside jnp code (`joint_type == JointType.REVOLUTE` traces exactly like `== 1`).

Joint map (per pixel / per Gaussian, the last axis of `[..., 11]`; docs/INTERFACES.md):
  JM_TYPE     0-2  type one-hot (GT) / logits (predicted); channel JM_TYPE.start + t is type t
  JM_AXIS     3-5  unit axis (canonical normalized frame)
  JM_PIVOT    6-8  pivot: a point of the axis line (GT: the point closest to the origin)
  JM_THETA    9    θ (rad) of revolute joints, from the lower limit (the closed configuration)
  JM_D        10   d (normalized units) of prismatic joints, from the lower limit
  JM_INVARIANT = 0-8 (the same in every state: the joint head's invariant branch, L_consist),
  JM_VARIANT = 9-10 (per state: the variant branch), JM_CHANNELS = 11.

Adding a joint type (e.g. a screw joint):
  1. `JointType`: a new member with the next code (the codes are stored in datasets; never
     renumber).
  2. The joint map: its one-hot channel widens `JM_TYPE`, and a new value channel (if its value
     is neither θ nor d) needs a `JM_*` index; every later slice moves, `JM_CHANNELS` grows.
     This changes the model's joint-head width (`model/heads/joint.py` sizes its decoders from
     `JM_INVARIANT` / `JM_VARIANT` / `JM_CHANNELS`), so checkpoints and stored datasets must be
     rebuilt, and docs/INTERFACES.md's joint-map line must follow.
  3. `JOINT_INFO`: its row (name, value channel, unit, URDF type, pivot / length flags) and its
     transform `(means, quats, unit axis, pivot, delta) -> (means, quats)`, which
     `geometry.articulate` applies to the Gaussians of that type.
  4. `URDF_TYPES`: the URDF joint types that load as it (`data.assets` reads URDFs through it;
     the URDF exporter writes `JOINT_INFO[t].urdf`).
  5. The places that treat types by algorithm rather than through the table: part discovery's
     clustering features and part fit (`infer/parts/`: `clustering.joint_features`,
     `fitting.fit_joint`, `fitting.same_joint`, `fitting.closed_positions`), the evaluation's
     error per type (`eval/matching.py`), the losses' per-type terms (`losses/joint.py`: θ / d
     Huber terms) and validation metrics (`train/evaluate.py`).
  `tests/test_joints.py` fails while a type lacks a row or the channel slices do not tile the
  joint map.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Callable, Optional

import jax.numpy as jnp

from artsplat_jax.geometry.quaternion import quat_from_axis_angle, quat_multiply
from artsplat_jax.geometry.rotation import rodrigues


class JointType(enum.IntEnum):
  """Joint-type codes (stored as int32 in datasets and batches)."""

  STATIC = 0
  REVOLUTE = 1
  PRISMATIC = 2


# Joint-map channels (see the module docstring).
JM_TYPE = slice(0, 3)
JM_AXIS = slice(3, 6)
JM_PIVOT = slice(6, 9)
JM_THETA = 9
JM_D = 10
JM_INVARIANT = slice(0, 9)
JM_VARIANT = slice(9, 11)
JM_CHANNELS = 11


def joint_map_to_world(joint_map, extri):
  """A joint map whose axis and pivot are in a camera's frame -> the same map in the world
  frame of that camera.

  joint_map [..., 11] (axis JM_AXIS and pivot JM_PIVOT in camera coordinates); extri [..., 3, 4]
  the camera's world-to-camera transform (x_cam = R x_world + t), broadcast against the joint
  map's leading dims (for a map [N, H, W, 11] pass extri[:, None, None]). Returns [..., 11]
  with axis Rᵀ a and pivot Rᵀ (p − t); type channels, θ and d are frame-free and pass through.
  Linear in the map: jit-, vmap- and grad-safe, a unit axis stays unit, the zero axis of static
  pixels stays zero. (The model's `joint_map_frame="view"`: each frame's joint head predicts in
  its own camera frame, and this composes it with the predicted camera.)
  """
  R = extri[..., :3, :3]
  t = extri[..., :3, 3]
  axis = jnp.einsum("...ji,...j->...i", R, joint_map[..., JM_AXIS])
  pivot = jnp.einsum("...ji,...j->...i", R, joint_map[..., JM_PIVOT] - t)
  return jnp.concatenate(
    [joint_map[..., JM_TYPE], axis, pivot, joint_map[..., JM_PIVOT.stop :]], axis=-1
  )


def width(channels: slice) -> int:
  """Number of channels of a joint-map slice (e.g. width(JM_INVARIANT) = 9)."""
  return channels.stop - channels.start


def _revolute(means, quats, axis, pivot, delta):
  """Rotation by delta (rad) about the line (axis unit, pivot): (R(μ − p) + p, q(â, Δ) ⊗ q)."""
  R = rodrigues(axis, delta)
  out_means = jnp.einsum("...ij,...j->...i", R, means - pivot) + pivot
  return out_means, quat_multiply(quat_from_axis_angle(axis, delta), quats)


def _prismatic(means, quats, axis, pivot, delta):
  """Translation by delta (length units of means) along the unit axis: (μ + Δ â, q)."""
  del pivot
  return means + delta[..., None] * axis, quats


@dataclasses.dataclass(frozen=True)
class JointInfo:
  """One joint type's row.

  name: "static" | "revolute" | "prismatic" (joints.json `type`, messages).
  value_channel: joint-map channel of its joint value (JM_THETA / JM_D), None for static.
  unit: unit of that value in the canonical frame ("rad" | "normalized"; "" for static).
  urdf: the URDF `<joint type>` it is written as.
  has_pivot: the joint is a line (its position matters: pivots are fitted, exported, scored);
    False = a direction only (pivot stored as 0).
  length_value: the value is a length (scaled with the object: by 1 / r̄ into normalized units,
    by the URDF scale on export); False = an angle.
  symbol: one-letter tag (axis overlays).
  transform: `(means [..,3], quats [..,4] wxyz, axis [..,3] unit, pivot [..,3], delta [..])
    -> (means, quats)`, or None (does not move).
  """

  type: JointType
  name: str
  value_channel: Optional[int]
  unit: str
  urdf: str
  has_pivot: bool
  length_value: bool
  symbol: str
  transform: Optional[Callable]


JOINT_INFO = {
  JointType.STATIC: JointInfo(
    JointType.STATIC, "static", None, "", "fixed", False, False, "S", None
  ),
  JointType.REVOLUTE: JointInfo(
    JointType.REVOLUTE, "revolute", JM_THETA, "rad", "revolute", True, False, "R", _revolute
  ),
  JointType.PRISMATIC: JointInfo(
    JointType.PRISMATIC, "prismatic", JM_D, "normalized", "prismatic", False, True, "P", _prismatic
  ),
}

# Joint types that move a part (every type with a transform), in code order.
MOVING_TYPES = tuple(t for t, info in JOINT_INFO.items() if info.transform is not None)

# Joint types whose value is a length (scaled with the object), in code order.
LENGTH_TYPES = tuple(t for t, info in JOINT_INFO.items() if info.length_value)

# URDF `<joint type>` -> JointType ("continuous" is a revolute joint without limits).
URDF_TYPES = {
  "fixed": JointType.STATIC,
  "revolute": JointType.REVOLUTE,
  "continuous": JointType.REVOLUTE,
  "prismatic": JointType.PRISMATIC,
}


def joint_info(joint_type) -> JointInfo:
  """The row of a joint type (an int code or a `JointType`); ValueError for an unknown code."""
  try:
    return JOINT_INFO[JointType(int(joint_type))]
  except ValueError:
    raise ValueError(
      f"unknown joint type {joint_type!r}; known: "
      + ", ".join(f"{int(t)} {i.name}" for t, i in JOINT_INFO.items())
    ) from None


def from_urdf(urdf_type: str) -> JointType:
  """The JointType of a URDF joint type string; ValueError for one this project cannot model."""
  try:
    return URDF_TYPES[urdf_type]
  except KeyError:
    raise ValueError(
      f"unsupported URDF joint type {urdf_type!r}; supported: {', '.join(URDF_TYPES)}"
    ) from None
