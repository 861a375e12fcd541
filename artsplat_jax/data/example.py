"""Assemble one training / evaluation example (docs/INTERFACES.md) from rendered frames.

Input frames are in the renderer's normalized object frame ("world"). The example's canonical
frame is the camera of image 0 (state 0, view 0); all lengths are divided by r̄, the mean
distance of valid foreground points from that camera over all frames of the example
(`geometry.normalize_to_first_camera`, VGGT's formula).

GT points are exact surface points of pixel centres: the renderer casts rays through
(j + 0.5, i + 0.5), so depth is unprojected with K's principal point shifted by -0.5
(`geometry.unproject_depth` uses integer pixel indices).
"""

from __future__ import annotations

import jax
import numpy as np

from artsplat_jax import geometry
from artsplat_jax.data import joint_map as jm
from artsplat_jax.data.assets import load_object

# jit once per shape: eager jnp would compile every primitive separately for each new shape.
_unproject = jax.jit(geometry.unproject_depth)
_normalize = jax.jit(geometry.normalize_to_first_camera)


def _centre_K_for_vggt_unproject(K):
  K = np.array(K, np.float32, copy=True)
  K[..., 0, 2] -= 0.5
  K[..., 1, 2] -= 0.5
  return K


def world_points(depth, extri, K):
  """Exact world points [..., H, W, 3] of pixel centres from z-depth [..., H, W] (0 -> 0)."""
  pts = np.asarray(
    _unproject(
      np.asarray(depth, np.float32), np.asarray(extri, np.float32), _centre_K_for_vggt_unproject(K)
    )
  )
  return np.where((np.asarray(depth) > 0)[..., None], pts, 0.0).astype(np.float32)


def _to_float_rgb(rgb):
  rgb = np.asarray(rgb)
  if rgb.dtype == np.uint8:
    return rgb.astype(np.float32) / 255.0
  return rgb.astype(np.float32)


def assemble_example(
  rgb,
  depth,
  part,
  extri,
  K,
  joint_types,
  axes,
  pivots,
  values,
  state_s,
  *,
  max_parts: int = jm.DEFAULT_MAX_PARTS,
  object_index: int = 0,
  targets: dict | None = None,
) -> dict:
  """One example dict (numpy).

  Args:
    rgb [S, V, H, W, 3] uint8 or float in [0, 1]; depth [S, V, H, W] world camera z (0 = bg);
    part [S, V, H, W] int; extri [S, V, 3, 4] world w2c; K [S, V, 3, 3].
    joint_types [J], axes [J, 3], pivots [J, 3]: joints in the world frame.
    values [S, J]: θ (rad) / d (world units) from the lower limit at each state.
    state_s [S, J]: normalized joint values of the states.
    targets: optional dict(rgb, depth, part, extri, K) with [S, T, ...] frames to express in
      the same canonical frame (evaluation layout) -> target_* keys.
  Returns the keys of docs/INTERFACES.md (+ target_* when targets is given).
  """
  depth = np.asarray(depth, np.float32)
  S, V, H, W = depth.shape
  if H % 14 or W % 14:
    raise ValueError(f"assemble_example: H, W must be multiples of 14, got {H}x{W}")
  part = np.asarray(part).astype(np.int32)
  extri = np.asarray(extri, np.float32)
  K = np.asarray(K, np.float32)
  mask = depth > 0
  N = S * V
  pts_w = world_points(depth, extri, K)
  ext_c, pts_c, rbar = _normalize(
    extri.reshape(N, 3, 4), pts_w.reshape(N, H, W, 3), mask.reshape(N, H, W)
  )
  rbar = float(rbar)
  ext_c = np.asarray(ext_c, np.float32).reshape(S, V, 3, 4)
  pts_c = np.asarray(pts_c, np.float32).reshape(S, V, H, W, 3)
  e0 = extri[0, 0]
  # The same cameras in the renderer's object frame, lengths / r̄ (the object-frame camera
  # auxiliary, `losses.pose_object_loss`): relative to frame 0 they are `extrinsics`.
  ext_o = extri.copy()
  ext_o[..., :3, 3] /= rbar
  jt, ja, jp, pv = jm.joint_table(joint_types, axes, pivots, max_parts)
  ja, jp = jm.canonicalize_joints(jt, ja, jp, e0, rbar)
  jv = jm.joint_value_table(np.asarray(values, np.float64).reshape(S, -1), jt, rbar, max_parts)
  jmap = np.stack([jm.joint_map(part[s], jt, ja, jp, jv[s]) for s in range(S)])
  s_pad = np.zeros((S, max_parts), np.float32)
  ss = np.asarray(state_s, np.float32).reshape(S, -1)
  s_pad[:, : ss.shape[1]] = ss
  ex = dict(
    images=_to_float_rgb(rgb),
    depth=np.where(mask, depth / rbar, 0.0).astype(np.float32),
    mask=mask,
    part=part,
    points=pts_c,
    extrinsics=ext_c,
    object_extrinsics=ext_o,
    intrinsics=K,
    joint_map=jmap,
    joint_type=jt,
    joint_axis=ja,
    joint_pivot=jp,
    joint_value=jv,
    part_valid=pv,
    rbar=np.float32(rbar),
    state_s=s_pad,
    object_index=np.int32(object_index),
  )
  if targets is not None:
    te = np.asarray(targets["extri"], np.float32)
    T = te.shape[1]
    tc = np.asarray(
      geometry.compose_extrinsics(te.reshape(S * T, 3, 4), geometry.invert_extrinsics(e0)[None])
    )
    tc = tc.reshape(S, T, 3, 4).copy()
    tc[..., :3, 3] /= rbar
    td = np.asarray(targets["depth"], np.float32)
    ex.update(
      target_images=_to_float_rgb(targets["rgb"]),
      target_extrinsics=tc,
      target_intrinsics=np.asarray(targets["K"], np.float32),
      target_depth=np.where(td > 0, td / rbar, 0.0).astype(np.float32),
      target_part=np.asarray(targets["part"]).astype(np.int32),
    )
  return ex


def world_to_canonical(extri0, rbar) -> np.ndarray:
  """[4, 4] similarity taking world (normalized object frame) points to canonical ones."""
  M = np.eye(4)
  M[:3, :4] = np.asarray(extri0, np.float64)
  M[:3, :] /= float(rbar)
  return M


def gt_part_meshes(example: dict, state: int, **load_kwargs):
  """GT per-part meshes (list[trimesh], index 0 base) of an eval example at its state `state`,
  in the example's canonical normalized frame.

  example: an eval example (`pipeline.load_eval_example`: object_dir, world_to_canonical
  [4, 4], center [3], scale, eval_states [2, J]); the object's meshes are taken from object
  units to the renderer's world (centre, scale) and then to canonical (world_to_canonical).
  load_kwargs go to `assets.load_object`."""
  obj = load_object(example["object_dir"], **load_kwargs)
  M = np.asarray(example["world_to_canonical"]) @ _normalization_matrix(
    example["center"], example["scale"]
  )
  out = []
  for m in obj.meshes_at(example["eval_states"][state]):
    m = m.copy()
    m.apply_transform(M)
    out.append(m)
  return out


def _normalization_matrix(center, scale):
  N = np.eye(4) * float(scale)
  N[3, 3] = 1.0
  N[:3, 3] = -np.asarray(center, np.float64) * float(scale)
  return N
