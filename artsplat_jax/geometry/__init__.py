"""Pure-jnp geometry: quaternions, rotations, lines, cameras, joint semantics, the
articulation transform and the `Gaussians` container.

Every function takes any leading batch dimensions, is jit/vmap/grad-safe and has finite values
and gradients at degenerate inputs (zero vectors, zero angles, coincident points).
Quaternions are (w, x, y, z); cameras are OpenCV world-to-camera.
"""

from artsplat_jax.geometry._safe import safe_norm, safe_normalize, safe_sqrt
from artsplat_jax.geometry.articulation import articulate
from artsplat_jax.geometry.camera import (
  camera_centers,
  compose_extrinsics,
  depth_to_camera_points,
  extri_intri_to_pose_encoding,
  invert_extrinsics,
  normalize_to_first_camera,
  pixel_grid,
  pose_encoding_relative_to_first,
  pose_encoding_to_extri_intri,
  project_points,
  to_homogeneous,
  transform_points,
  unproject_depth,
  vggt_to_pixel_center_K,
)
from artsplat_jax.geometry.gaussians import GAUSSIAN_FIELDS, Gaussians, as_gaussians
from artsplat_jax.geometry.joints import (
  JM_AXIS,
  JM_CHANNELS,
  JM_D,
  JM_INVARIANT,
  JM_PIVOT,
  JM_THETA,
  JM_TYPE,
  JM_VARIANT,
  JOINT_INFO,
  LENGTH_TYPES,
  MOVING_TYPES,
  URDF_TYPES,
  JointInfo,
  JointType,
  from_urdf,
  joint_info,
)
from artsplat_jax.geometry.lines import (
  axis_angle_error_deg,
  closest_point_on_line,
  line_distance,
  perpendicular_distance,
  plucker,
)
from artsplat_jax.geometry.parts import gaussians_to_state, part_joints, part_means
from artsplat_jax.geometry.quaternion import (
  quat_conjugate,
  quat_from_axis_angle,
  quat_multiply,
  quat_normalize,
  quat_to_rotmat,
  rotmat_to_quat,
  wxyz_to_xyzw,
  xyzw_to_wxyz,
)
from artsplat_jax.geometry.rotation import rodrigues, rotation_angle, skew

__all__ = [
  "GAUSSIAN_FIELDS",
  "Gaussians",
  "as_gaussians",
  "JM_AXIS",
  "JM_CHANNELS",
  "JM_D",
  "JM_INVARIANT",
  "JM_PIVOT",
  "JM_THETA",
  "JM_TYPE",
  "JM_VARIANT",
  "JOINT_INFO",
  "LENGTH_TYPES",
  "MOVING_TYPES",
  "URDF_TYPES",
  "JointInfo",
  "JointType",
  "from_urdf",
  "joint_info",
  "articulate",
  "axis_angle_error_deg",
  "camera_centers",
  "gaussians_to_state",
  "part_joints",
  "part_means",
  "closest_point_on_line",
  "compose_extrinsics",
  "depth_to_camera_points",
  "extri_intri_to_pose_encoding",
  "invert_extrinsics",
  "line_distance",
  "normalize_to_first_camera",
  "pose_encoding_relative_to_first",
  "perpendicular_distance",
  "pixel_grid",
  "plucker",
  "pose_encoding_to_extri_intri",
  "project_points",
  "quat_conjugate",
  "quat_from_axis_angle",
  "quat_multiply",
  "quat_normalize",
  "quat_to_rotmat",
  "rodrigues",
  "rotation_angle",
  "rotmat_to_quat",
  "safe_norm",
  "safe_normalize",
  "safe_sqrt",
  "skew",
  "to_homogeneous",
  "transform_points",
  "unproject_depth",
  "vggt_to_pixel_center_K",
  "wxyz_to_xyzw",
  "xyzw_to_wxyz",
]
