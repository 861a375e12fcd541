"""Exports of a Reconstruction, one module per format: `ply` (3DGS PLY), `json_files`
(joints.json, cameras.json), `urdf` (URDF + meshes), `animation` (GIF / MP4 sweeps and orbits),
`axes` (axis-overlay PNGs), `motion` (parts without observed motion, as every format treats
them) and `folder` (`export_all`: everything into one folder). This package re-exports their
public names (`from artsplat_jax.infer import export; export.write_ply(...)`). JSON files are
strict JSON (`io_json`: null, never NaN).

Frames and units: everything is in the canonical frame of the first input camera (OpenCV axes:
x right, y down, z forward; world-to-camera extrinsics), lengths in normalized units (divided by
r̄, the mean distance of the foreground from that camera), angles in radians.
"""

from artsplat_jax.infer.export.animation import (
  orbit_cameras,
  sweep_targets,
  write_animation,
  write_orbit,
  write_orbit_gif,
  write_sweep,
  write_sweep_gif,
)
from artsplat_jax.infer.export.axes import axis_segment, write_axis_overlays
from artsplat_jax.infer.export.folder import EXPORT_OUTPUTS, export_all
from artsplat_jax.infer.export.json_files import (
  cameras_dict,
  joints_dict,
  write_cameras_json,
  write_joints_json,
)
from artsplat_jax.infer.export.motion import motion_note, unobserved_motion
from artsplat_jax.infer.export.ply import read_ply, write_ply
from artsplat_jax.infer.export.urdf import (
  URDF_DAMPING_TIME,
  URDF_DENSITY,
  URDF_MAX_GRAVITY_SPEED,
  closed_target,
  part_meshes,
  read_urdf_frame,
  urdf_frame,
  write_urdf,
)

__all__ = [
  "write_ply",
  "read_ply",
  "joints_dict",
  "write_joints_json",
  "cameras_dict",
  "write_cameras_json",
  "part_meshes",
  "write_urdf",
  "write_animation",
  "sweep_targets",
  "unobserved_motion",
  "motion_note",
  "write_sweep",
  "write_orbit",
  "write_sweep_gif",
  "write_orbit_gif",
  "write_axis_overlays",
  "orbit_cameras",
  "export_all",
  "EXPORT_OUTPUTS",
  "urdf_frame",
  "read_urdf_frame",
  "URDF_DENSITY",
  "URDF_DAMPING_TIME",
  "URDF_MAX_GRAVITY_SPEED",
  "closed_target",
  "axis_segment",
]
