"""Frames of a Reconstruction: the canonical (camera 0) frame, the gravity-aligned frame and
viewing cameras placed in it (host-side numpy).

* Canonical frame: the OpenCV frame of the *predicted* camera of input image 0 (state 0,
  view 0): x right, y down, z forward. The camera head predicts camera 0 freely (it is only
  trained towards the identity), so `to_first_camera` moves every output (Gaussians, joints,
  cameras) into that camera's frame, after which image 0's world-to-camera is exactly [I | 0].
* Gravity-aligned frame ("G", the URDF's frame): z = the estimated up, x = camera 0's x axis
  made horizontal, y = z x x; origin on the floor below the object's centre (the lowest
  Gaussians at z = 0). Up comes from the cameras (`estimate_up`): input photos have no roll, so
  every camera's x axis is horizontal, and up is the direction orthogonal to all of them, signed
  toward the cameras (they look at the object from above its equator).

Lengths are in normalized units throughout; 4x4 matrices act on column vectors, and
`canonical_from_gravity` maps G coordinates to canonical ones (p_c = R p_g + t).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from artsplat_jax.geometry.joints import joint_info
from artsplat_jax.infer.reconstruction import Reconstruction

__all__ = [
  "rotate_sh",
  "transform_reconstruction",
  "to_first_camera",
  "estimate_up",
  "gravity_frame",
  "look_at",
  "view_camera",
  "object_center",
  "MIN_XAXIS_SPREAD",
]

# Camera x axes (unit vectors) must span a plane for up to be their common normal: the second
# singular value of the stacked axes [N, 3] is ~sqrt(N / 2) sin(spread) for a spread of
# azimuths. Below this relative value (about 6 deg of spread) the cameras do not pin up down
# and camera 0's own up (-y, orthogonal to its x axis) is used instead.
MIN_XAXIS_SPREAD = 0.1
# Cameras whose mean elevation over the object is below this (sine of ~2 deg) do not tell up
# from down; their own up vectors (-y) do.
_MIN_SIN_ELEVATION = 0.035
# Fraction of the lowest Gaussians (along up) ignored when placing the floor (outliers).
_FLOOR_QUANTILE = 0.01


def _sh_numpy_basis(dirs, degree):
  from artsplat_jax.splat.sh import sh_basis

  return np.asarray(sh_basis(np.asarray(dirs, np.float64), degree), np.float64)


def rotate_sh(sh: np.ndarray, R: np.ndarray) -> np.ndarray:
  """SH coefficients [M, K, C] of colours seen in a frame rotated by R (new = R old).

  color'(R d) = color(d): per band the coefficients mix by the band's rotation matrix, found
  here by least squares of the basis at 64 well-spread directions (exact to float precision
  since each band's space is closed under rotation). K = 1 returns sh unchanged.
  """
  from artsplat_jax.splat.sh import sh_degree_from_coeffs

  sh = np.asarray(sh, np.float32)
  k = sh.shape[1]
  deg = sh_degree_from_coeffs(k)
  if deg == 0:
    return sh.copy()
  # Fibonacci sphere: well conditioned for degree <= 4 (25 unknowns per band stack).
  n = 64
  i = np.arange(n) + 0.5
  phi = np.arccos(1 - 2 * i / n)
  th = np.pi * (1 + 5**0.5) * i
  d_new = np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], -1)
  A = _sh_numpy_basis(d_new, deg)  # Y(d') [n, K]
  B = _sh_numpy_basis(d_new @ np.asarray(R, np.float64), deg)  # Y(R^T d') (rows d'^T R)
  M = np.linalg.lstsq(A, B, rcond=None)[0]  # A M = B  ->  c' = M c
  M[0, :] = 0.0
  M[:, 0] = 0.0
  M[0, 0] = 1.0
  # bands do not mix: one BLAS product per band (band l has 2l + 1 coefficients)
  M = M.astype(np.float32)
  out = np.empty_like(sh)
  out[:, 0] = sh[:, 0]
  for band in range(1, deg + 1):
    a, b = band * band, (band + 1) * (band + 1)
    out[:, a:b] = np.tensordot(sh[:, a:b], M[a:b, a:b], axes=([1], [1])).transpose(0, 2, 1)
  return out


def _rigid(T):
  T = np.asarray(T, np.float64)
  if T.shape == (3, 4):
    T = np.vstack([T, [0, 0, 0, 1]])
  if T.shape != (4, 4):
    raise ValueError(f"frame: a rigid transform must be [4, 4] or [3, 4], got {T.shape}")
  R = T[:3, :3]
  if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
    raise ValueError("frame: the transform's rotation is not orthonormal with det +1")
  return T


def transform_reconstruction(recon: Reconstruction, T) -> Reconstruction:
  """The same reconstruction in a new frame, p_new = R p + t (T = [[R, t], [0, 1]], rigid).

  Gaussian centres and rotations, SH (view-dependent colour turns with the frame), joint axes
  and pivots (pivot re-taken as the line's point closest to the new origin), and the input
  cameras (w2c' = w2c T^-1) all move; joint values, scales and opacities do not.
  """
  from artsplat_jax import geometry

  T = _rigid(T)
  R, t = T[:3, :3], T[:3, 3]
  means = (recon.means.astype(np.float64) @ R.T + t).astype(np.float32)
  qR = np.asarray(geometry.rotmat_to_quat(R.astype(np.float32)), np.float32)
  quats = (
    np.asarray(geometry.quat_multiply(qR[None], recon.quats), np.float32)
    if recon.num_gaussians
    else recon.quats
  )
  parts = []
  for p in recon.parts:
    a = R @ np.asarray(p.axis, np.float64)
    a /= np.linalg.norm(a)
    if joint_info(p.joint_type).has_pivot:
      piv = R @ np.asarray(p.pivot, np.float64) + t
      piv = piv - (piv @ a) * a
    else:
      piv = np.zeros(3)
    parts.append(dataclasses.replace(p, axis=a, pivot=piv, values=np.array(p.values, np.float64)))
  Tinv = np.linalg.inv(T)
  s_, v_ = recon.extrinsics.shape[:2]
  E = np.tile(np.eye(4), (s_, v_, 1, 1))
  E[..., :3, :] = recon.extrinsics
  ext = (E @ Tinv)[..., :3, :].astype(np.float32)
  return dataclasses.replace(
    recon, means=means, quats=quats, sh=rotate_sh(recon.sh, R), parts=parts, extrinsics=ext
  )


def to_first_camera(recon: Reconstruction) -> Reconstruction:
  """`recon` in the frame of its input camera 0: image 0's extrinsics become exactly [I | 0]."""
  out = transform_reconstruction(recon, recon.extrinsics[0, 0])
  out.extrinsics[0, 0] = np.eye(3, 4, dtype=np.float32)
  return out


def object_center(recon: Reconstruction) -> np.ndarray:
  """Robust centre [3] of the Gaussians (median; camera 0's axis at depth 1 if empty)."""
  if recon.num_gaussians == 0:
    return np.array([0.0, 0.0, 1.0])
  return np.median(recon.means.astype(np.float64), 0)


def estimate_up(extrinsics: np.ndarray, center=None) -> tuple[np.ndarray, str]:
  """Up [3] (unit, the extrinsics' world frame) from cameras without roll.

  Args:
    extrinsics: [..., 3, 4] w2c of the input cameras (camera 0 first).
    center: [3] a point of the object (default: camera 0's optical axis at depth 1); only
      used for the sign.
  Returns:
    (up, source): source "cameras" (the common normal of the cameras' x axes, signed toward
    the cameras; by their own -y if they are level with the object) or "camera0" (the x
    axes are nearly parallel, see MIN_XAXIS_SPREAD: camera 0's -y made orthogonal to them).
  """
  E = np.asarray(extrinsics, np.float64).reshape(-1, 3, 4)
  R = E[:, :, :3]
  xs = R[:, 0, :]  # each camera's x axis in the world
  _, s, vt = np.linalg.svd(xs, full_matrices=True)
  s = np.concatenate([s, np.zeros(3 - s.size)])
  if s[1] >= MIN_XAXIS_SPREAD * max(s[0], 1e-12):
    up, source = vt[2], "cameras"
  else:  # camera 0's up, made orthogonal to the mean x axis
    xbar = vt[0]
    up = -R[0, 1, :]
    up = up - (up @ xbar) * xbar
    source = "camera0"
  up = up / max(np.linalg.norm(up), 1e-12)
  if source == "camera0":  # -y of camera 0: its sign is already right
    return up, source
  centers = -np.einsum("nji,nj->ni", R, E[:, :, 3])  # -R^T t
  c = centers[0] + R[0, 2] if center is None else np.asarray(center, np.float64)
  rel = centers - c
  # sine of the cameras' mean elevation over the object, signed by the candidate up
  height = float((rel @ up).sum() / max(np.linalg.norm(rel, axis=1).sum(), 1e-12))
  if abs(height) < _MIN_SIN_ELEVATION:
    # cameras about level with the object: a roll-free camera's own up (-y) points up
    height = float((-R[:, 1, :] @ up).sum())
  return (up if height >= 0 else -up), source


def gravity_frame(recon: Reconstruction) -> dict:
  """The gravity-aligned frame G of a reconstruction (see the module docstring).

  Returns dict(up [3] canonical, up_source str, canonical_from_gravity [4, 4]).
  """
  center = object_center(recon)
  up, source = estimate_up(recon.extrinsics, center)
  x = recon.extrinsics[0, 0, 0, :3].astype(np.float64)
  x = x - (x @ up) * up
  if np.linalg.norm(x) < 1e-6:  # camera 0 looks along up: any horizontal x
    x = np.cross(up, [1.0, 0, 0]) if abs(up[0]) < 0.9 else np.cross(up, [0, 1.0, 0])
  x /= np.linalg.norm(x)
  y = np.cross(up, x)
  floor = (
    float(np.quantile(recon.means.astype(np.float64) @ up, _FLOOR_QUANTILE))
    if recon.num_gaussians
    else float(center @ up)
  )
  origin = center - (center @ up - floor) * up
  T = np.eye(4)
  T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, up, origin
  return dict(up=up, up_source=source, canonical_from_gravity=T)


def look_at(eyes: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
  """OpenCV w2c [N, 3, 4] of cameras at eyes [N, 3] looking at target [3], no roll about up.

  x right = forward x up, y down = forward x right. A camera looking along +-up gets an
  arbitrary but valid horizontal x axis.
  """
  eyes = np.asarray(eyes, np.float64).reshape(-1, 3)
  up = np.asarray(up, np.float64)
  out = []
  for eye in eyes:
    f = np.asarray(target, np.float64) - eye
    f /= max(np.linalg.norm(f), 1e-12)
    r = np.cross(f, up)
    if np.linalg.norm(r) < 1e-9:
      r = np.cross(f, [1.0, 0, 0]) if abs(f[0]) < 0.9 else np.cross(f, [0, 1.0, 0])
    r /= np.linalg.norm(r)
    dn = np.cross(f, r)
    Rm = np.stack([r, dn, f])
    out.append(np.concatenate([Rm, (-Rm @ eye)[:, None]], 1))
  return np.stack(out).astype(np.float32)


def view_camera(
  recon: Reconstruction, azimuth_deg, elevation_deg, distance=None, up=None
) -> tuple[np.ndarray, np.ndarray]:
  """Cameras looking at the object's centre from (azimuth, elevation) about the up direction.

  azimuth 0 is input camera 0's side of the object, increasing counter-clockwise seen from
  above; elevation is above the horizontal plane (degrees; scalars or [N]). distance: from the
  centre (default camera 0's). up: default `estimate_up`. Intrinsics are camera 0's.
  Returns (extrinsics [N, 3, 4] canonical w2c, K [N, 3, 3]).
  """
  center = object_center(recon)
  up = estimate_up(recon.extrinsics, center)[0] if up is None else np.asarray(up, float)
  up = up / np.linalg.norm(up)
  c0 = -recon.extrinsics[0, 0, :, :3].T.astype(np.float64) @ recon.extrinsics[0, 0, :, 3]
  dist = float(np.linalg.norm(c0 - center)) if distance is None else float(distance)
  dist = max(dist, 1e-3)
  start = c0 - center
  start = start - (start @ up) * up
  if np.linalg.norm(start) < 1e-6:  # camera 0 straight above: start behind its y axis
    start = recon.extrinsics[0, 0, 1, :3].astype(np.float64)
    start = start - (start @ up) * up
  start /= np.linalg.norm(start)
  side = np.cross(up, start)
  az = np.radians(np.asarray(azimuth_deg, np.float64).reshape(-1))
  el = np.radians(np.asarray(elevation_deg, np.float64).reshape(-1))
  az, el = np.broadcast_arrays(az, el)
  d = np.cos(az)[:, None] * start + np.sin(az)[:, None] * side
  eyes = center + dist * (np.cos(el)[:, None] * d + np.sin(el)[:, None] * up)
  ext = look_at(eyes, center, up)
  return ext, np.tile(recon.intrinsics[0, 0], (ext.shape[0], 1, 1)).astype(np.float32)
