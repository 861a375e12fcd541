"""Pinhole cameras: VGGT's pose encoding, unprojection, projection and the first-camera frame.

Conventions: OpenCV camera axes (x right, y down, z forward); extrinsics are world-to-camera
[R | t] of shape [..., 3, 4]; intrinsics K [..., 3, 3] in pixels.

Pixel conventions differ on purpose between the two places they meet:
- VGGT's unprojection (`unproject_depth`, `project_points(..., pixel_centers=False)`) puts pixel
  (row i, col j) at (u, v) = (j, i), integer indices, with the principal point at (W/2, H/2). We
  keep it so that pretrained VGGT/AnySplat weights see the geometry they were trained on.
- The rasterizer puts pixel (i, j)'s centre at (j + 0.5, i + 0.5) (gsplat). Rendering a point
  cloud built by `unproject_depth` with the same K therefore shifts it by half a pixel; callers
  that need exact agreement shift K's principal point by +0.5 (see `vggt_to_pixel_center_K`).
"""

import jax.numpy as jnp

from artsplat_jax.geometry._safe import safe_norm
from artsplat_jax.geometry.quaternion import (
  quat_conjugate,
  quat_multiply,
  quat_normalize,
  quat_to_rotmat,
  rotmat_to_quat,
  wxyz_to_xyzw,
  xyzw_to_wxyz,
)

# FoV is clamped away from 0 so tan(fov / 2) never divides by zero (VGGT's head ends in a ReLU).
_MIN_FOV = 1e-6


def to_homogeneous(extri):
  """[..., 3, 4] -> [..., 4, 4] by appending the row (0, 0, 0, 1)."""
  bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], extri.dtype), extri.shape[:-2] + (1, 4))
  return jnp.concatenate([extri, bottom], axis=-2)


def invert_extrinsics(extri):
  """Closed-form inverse of a rigid [R | t] [..., 3, 4] (w2c <-> c2w). -> [..., 3, 4]."""
  R, t = extri[..., :3, :3], extri[..., :3, 3]
  Rt = jnp.swapaxes(R, -1, -2)
  return jnp.concatenate([Rt, -jnp.einsum("...ij,...j->...i", Rt, t)[..., None]], axis=-1)


def compose_extrinsics(a, b):
  """Rigid composition a ∘ b (apply b, then a) of [..., 3, 4] transforms. -> [..., 3, 4]."""
  Ra, ta = a[..., :3, :3], a[..., :3, 3]
  Rb, tb = b[..., :3, :3], b[..., :3, 3]
  R = Ra @ Rb
  t = jnp.einsum("...ij,...j->...i", Ra, tb) + ta
  return jnp.concatenate([R, t[..., None]], axis=-1)


def camera_centers(extri):
  """World positions of the camera centres, −Rᵀ t, for w2c extrinsics [..., 3, 4]. -> [..., 3]."""
  return invert_extrinsics(extri)[..., :3, 3]


def extri_intri_to_pose_encoding(extri, intri, height, width):
  """VGGT's "absT_quaR_FoV" encoding [..., 9] of w2c extrinsics [..., 3, 4] and K [..., 3, 3].

  Layout (VGGT's, kept for weight compatibility): [0:3] t, [3:7] rotation quaternion in
  (x, y, z, w) order with w >= 0, [7] fov_h = 2 atan((H/2)/fy), [8] fov_w = 2 atan((W/2)/fx),
  radians. height/width: image size in pixels (Python or array scalars).
  """
  t = extri[..., :3, 3]
  q = wxyz_to_xyzw(rotmat_to_quat(extri[..., :3, :3]))
  fy, fx = intri[..., 1, 1], intri[..., 0, 0]
  fov_h = 2.0 * jnp.arctan((height / 2.0) / fy)
  fov_w = 2.0 * jnp.arctan((width / 2.0) / fx)
  return jnp.concatenate([t, q, fov_h[..., None], fov_w[..., None]], axis=-1)


def pose_encoding_to_extri_intri(enc, height, width):
  """Decode VGGT's pose encoding [..., 9] into (extrinsics [..., 3, 4] w2c, K [..., 3, 3]).

  The quaternion (x, y, z, w) need not be unit (VGGT does not normalize it); the rotation uses
  s = 2/|q|². The principal point is the image centre (W/2, H/2); zero skew.
  """
  t = enc[..., 0:3]
  R = quat_to_rotmat(xyzw_to_wxyz(enc[..., 3:7]))
  fov_h = jnp.maximum(enc[..., 7], _MIN_FOV)
  fov_w = jnp.maximum(enc[..., 8], _MIN_FOV)
  fy = (height / 2.0) / jnp.tan(fov_h / 2.0)
  fx = (width / 2.0) / jnp.tan(fov_w / 2.0)
  extri = jnp.concatenate([R, t[..., None]], axis=-1)
  zero = jnp.zeros_like(fx)
  one = jnp.ones_like(fx)
  cx = jnp.full_like(fx, width / 2.0)
  cy = jnp.full_like(fx, height / 2.0)
  K = jnp.stack(
    [
      jnp.stack([fx, zero, cx], -1),
      jnp.stack([zero, fy, cy], -1),
      jnp.stack([zero, zero, one], -1),
    ],
    -2,
  )
  return extri, K


def pose_encoding_relative_to_first(enc):
  """Pose encodings of N frames in any common frame -> the same cameras relative to frame 0.

  With w2c E_i = [R_i | t_i] in a shared (e.g. object-centred) frame, the relative camera is
  E_i E_0⁻¹ = [R_i R_0ᵀ | t_i − R_i R_0ᵀ t_0], in quaternions q_i ⊗ q_0⁻¹ — so frame 0 becomes
  exactly the identity and a rotation or translation applied to every frame's shared frame
  cancels. The quaternions are normalized first (the head's need not be unit; a zero one counts
  as the identity) and the result is standardized to w >= 0 as the GT encoding is; FoVs are
  each frame's own.

  Args:
    enc: [..., N, 9] VGGT layout (t [0:3], quaternion xyzw [3:7], fov_h, fov_w [7:9]).
  Returns:
    [..., N, 9] in the same layout, frame 0 = (0, 0, 0, 0, 0, 0, 1, fov_h0, fov_w0).
  """
  t = enc[..., 0:3]
  q = quat_normalize(xyzw_to_wxyz(enc[..., 3:7]))
  q_rel = quat_multiply(q, quat_conjugate(q[..., :1, :]))
  q_rel = jnp.where(q_rel[..., :1] < 0, -q_rel, q_rel)
  t_rel = t - jnp.einsum("...ij,...j->...i", quat_to_rotmat(q_rel), t[..., :1, :])
  return jnp.concatenate([t_rel, wxyz_to_xyzw(q_rel), enc[..., 7:9]], axis=-1)


def pixel_grid(height, width, dtype=jnp.float32):
  """VGGT's integer pixel grid: (u [H, W], v [H, W]) with u = column j, v = row i (no +0.5)."""
  v, u = jnp.meshgrid(
    jnp.arange(height, dtype=dtype), jnp.arange(width, dtype=dtype), indexing="ij"
  )
  return u, v


def depth_to_camera_points(depth, intri):
  """Camera-frame points [..., H, W, 3] of a z-depth map [..., H, W] (VGGT pixel grid)."""
  H, W = depth.shape[-2], depth.shape[-1]
  u, v = pixel_grid(H, W, depth.dtype)
  fx = intri[..., 0, 0][..., None, None]
  fy = intri[..., 1, 1][..., None, None]
  cx = intri[..., 0, 2][..., None, None]
  cy = intri[..., 1, 2][..., None, None]
  x = (u - cx) * depth / fx
  y = (v - cy) * depth / fy
  return jnp.stack([x, y, depth], axis=-1)


def unproject_depth(depth, extri, intri):
  """World points [..., H, W, 3] of a z-depth map [..., H, W] seen by camera (extri, intri).

  extri: [..., 3, 4] world-to-camera; intri: [..., 3, 3] pixels. VGGT's pixel convention
  (integer indices, see module docstring): X_cam = ((u − cx) d/fx, (v − cy) d/fy, d),
  X_world = Rᵀ (X_cam − t). Differentiable in depth and both cameras.
  """
  pc = depth_to_camera_points(depth, intri)
  R = extri[..., :3, :3][..., None, None, :, :]
  t = extri[..., :3, 3][..., None, None, :]
  return jnp.einsum("...ji,...j->...i", R, pc - t)


def transform_points(extri, points):
  """Apply a rigid [..., 3, 4] transform to points [..., 3] (broadcast over extra dims).

  For points [N, H, W, 3] and extri [N, 3, 4] pass extri[:, None, None].
  """
  R, t = extri[..., :3, :3], extri[..., :3, 3]
  return jnp.einsum("...ij,...j->...i", R, points) + t


def project_points(points, extri, intri, pixel_centers=False):
  """Project world points [..., 3] with camera (extri [..., 3, 4], intri [..., 3, 3]).

  Returns (uv [..., 2] in pixels, z [...] camera depth). With pixel_centers=False the result
  uses VGGT's integer-index convention (inverse of `unproject_depth`); with True, the
  rasterizer's convention where pixel (i, j)'s centre is at (j + 0.5, i + 0.5). z is not clamped:
  callers mask points with z <= 0.
  """
  pc = transform_points(extri, points)
  z = pc[..., 2]
  zs = jnp.where(jnp.abs(z) > 1e-12, z, 1e-12)
  u = intri[..., 0, 0] * pc[..., 0] / zs + intri[..., 0, 2]
  v = intri[..., 1, 1] * pc[..., 1] / zs + intri[..., 1, 2]
  uv = jnp.stack([u, v], axis=-1)
  if pixel_centers:
    uv = uv + 0.5
  return uv, z


def vggt_to_pixel_center_K(intri):
  """K whose pixel-centre projection equals VGGT's integer-index projection: cx, cy += 0.5."""
  return intri.at[..., 0, 2].add(0.5).at[..., 1, 2].add(0.5)


def normalize_to_first_camera(extrinsics, points, valid):
  """VGGT's scene normalization: world := camera 0's frame, then all lengths divided by r̄.

  Args:
    extrinsics: [N, 3, 4] world-to-camera of the N frames (frame 0 = the reference camera).
    points: [N, H, W, 3] world points per pixel (any world frame, consistent with extrinsics).
    valid: [N, H, W] bool, pixels whose points count (foreground with valid depth).

  Returns:
    (extrinsics' [N, 3, 4], points' [N, H, W, 3], rbar []): E_i' = E_i E_0⁻¹ with translations
    divided by r̄; points in camera-0 coordinates divided by r̄; r̄ = Σ_valid |X'| / (count + 1e-3)
    (VGGT's formula), clamped to [1e-6, 1e6]. An empty mask gives the clamp's lower bound and
    finite (zero) points; invalid pixels are zeroed.
  """
  c2w0 = invert_extrinsics(extrinsics[0])
  ext = compose_extrinsics(extrinsics, c2w0[None])
  pts = transform_points(extrinsics[0], points)
  validf = valid.astype(points.dtype)
  dist = safe_norm(pts) * validf
  rbar = jnp.sum(dist) / (jnp.sum(validf) + 1e-3)
  rbar = jnp.clip(rbar, 1e-6, 1e6)
  ext = ext.at[..., :3, 3].divide(rbar)
  pts = pts / rbar * validf[..., None]
  return ext, pts, rbar
