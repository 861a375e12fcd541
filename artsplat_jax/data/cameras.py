"""Camera layouts of the paper (App. A training, App. C evaluation) and pinhole helpers (numpy).

World frame: the renderer's normalized object frame (z up, object centre at the origin).
Cameras are OpenCV (x right, y down, z forward), world-to-camera extrinsics [.., 3, 4];
intrinsics K [3, 3] in pixels with the principal point at the image centre (W/2, H/2) in the
rasterizer's pixel-centre convention (pixel (i, j)'s centre is at (j + 0.5, i + 0.5)).
Angles: elevation above the horizontal plane, azimuth about +z from +x, degrees at the API.
"""

from __future__ import annotations

import numpy as np

# App. A: main layer 5 x 8 bins over elevation [0, 72] deg, top layer 2 x 4 over [72, 85] deg.
TRAIN_LAYERS = ((5, 8, (0.0, 72.0)), (2, 4, (72.0, 85.0)))
# App. C: 4 input views (1 x 4 over [5, 60]) and 12 targets (3 x 4 over [0, 90]).
EVAL_INPUT_LAYER = (1, 4, (5.0, 60.0))
EVAL_TARGET_LAYER = (3, 4, (0.0, 90.0))


def intrinsics(height: int, width: int, fov_deg: float) -> np.ndarray:
  """[3, 3] K with horizontal and vertical FoV fov_deg on the shorter side, square pixels."""
  if not (0.0 < fov_deg < 180.0):
    raise ValueError(f"intrinsics: fov_deg must be in (0, 180), got {fov_deg}")
  f = 0.5 * min(height, width) / np.tan(np.deg2rad(fov_deg) / 2)
  return np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]], np.float32)


def look_at(elev_deg, azim_deg, radius, target=(0.0, 0.0, 0.0)) -> np.ndarray:
  """World-to-camera [N, 3, 4] of cameras on a sphere around target, looking at it, no roll.

  elev_deg, azim_deg: [N]; radius: scalar or [N]. The camera's x axis is horizontal
  (-sin a, cos a, 0), so the frame is defined even straight above the target (elev = 90).
  """
  e = np.deg2rad(np.asarray(elev_deg, np.float64).reshape(-1))
  a = np.deg2rad(np.asarray(azim_deg, np.float64).reshape(-1))
  r = np.broadcast_to(np.asarray(radius, np.float64), e.shape)
  d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1)  # target -> eye
  eye = np.asarray(target, np.float64) + r[:, None] * d
  fwd = -d
  right = np.stack([-np.sin(a), np.cos(a), np.zeros_like(a)], -1)
  down = np.cross(fwd, right)
  R = np.stack([right, down, fwd], 1)  # rows: camera axes in world
  t = -np.einsum("nij,nj->ni", R, eye)
  return np.concatenate([R, t[..., None]], -1).astype(np.float32)


def stratified_angles(
  rng: np.random.Generator, n_elev: int, n_azim: int, elev_range, azim_range=(-180.0, 180.0)
):
  """One jittered (elev, azim) per cell of an n_elev x n_azim grid. -> (elev [n], azim [n]) deg."""
  e0, e1 = elev_range
  a0, a1 = azim_range
  ie, ia = np.meshgrid(np.arange(n_elev), np.arange(n_azim), indexing="ij")
  ie, ia = ie.reshape(-1), ia.reshape(-1)
  elev = e0 + (ie + rng.random(ie.shape)) * (e1 - e0) / n_elev
  azim = a0 + (ia + rng.random(ia.shape)) * (a1 - a0) / n_azim
  return elev, azim


def layout_angles(rng, layers):
  """Concatenate stratified_angles over layers ((n_elev, n_azim, (e0, e1)), ...)."""
  es, az = [], []
  for ne, na, er in layers:
    e, a = stratified_angles(rng, ne, na, er)
    es.append(e)
    az.append(a)
  return np.concatenate(es), np.concatenate(az)


def training_cameras(rng, radius):
  """The 48-view training layout of App. A. -> (extri [48, 3, 4], elev [48], azim [48])."""
  e, a = layout_angles(rng, TRAIN_LAYERS)
  return look_at(e, a, radius), e, a


def eval_cameras(rng, radius):
  """App. C: 4 input + 12 target views. -> (extri [16, 3, 4] inputs first, elev, azim)."""
  e, a = layout_angles(rng, (EVAL_INPUT_LAYER, EVAL_TARGET_LAYER))
  return look_at(e, a, radius), e, a


def fit_distance(points, elev_deg, azim_deg, fov_deg: float, margin: float = 1.08) -> np.ndarray:
  """Per view, the smallest camera distance at which every point [n, 3] (around the look-at
  target at the origin) lies inside a square FoV of fov_deg, the half-width enlarged by
  `margin`. Cameras look at the origin with no roll. -> [V] distances."""
  pts = np.asarray(points, np.float64).reshape(-1, 3)
  ex = look_at(elev_deg, azim_deg, 1.0)
  R = ex[:, :, :3].astype(np.float64)  # [V, 3, 3] rows: right, down, forward
  c = np.einsum("vij,nj->vni", R, pts)  # camera-oriented coords, origin at the target
  lateral = np.maximum(np.abs(c[..., 0]), np.abs(c[..., 1]))
  tan = np.tan(np.deg2rad(fov_deg) / 2) / margin
  # a point at forward offset f is at depth (dist + f); it fits if lateral <= tan (dist + f)
  need = (lateral / tan - c[..., 2]).max(axis=1)
  near = (-c[..., 2]).max(axis=1) + 0.05 * np.abs(pts).max()  # keep every point in front
  return np.maximum(need, near)


def camera_distance(object_radius: float, fov_deg: float, margin: float = 1.05) -> float:
  """Distance at which a sphere of object_radius around the target just fits the FoV (x margin)."""
  return float(margin * object_radius / np.sin(np.deg2rad(fov_deg) / 2))


_RAY_CACHE = {}


def _camera_rays(K, height, width):
  """Unit camera-frame ray directions [H*W, 3] float64 through pixel centres and their z
  component [H*W] (cached per (K, H, W): the same grid serves every view of a build)."""
  key = (tuple(np.round(np.asarray(K, np.float64).reshape(-1), 9)), height, width)
  if key not in _RAY_CACHE:
    if len(_RAY_CACHE) > 16:
      _RAY_CACHE.clear()
    j, i = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    dc = np.stack([(j - K[0, 2]) / K[0, 0], (i - K[1, 2]) / K[1, 1], np.ones_like(j)], -1).reshape(
      -1, 3
    )
    n = np.linalg.norm(dc, axis=-1)
    _RAY_CACHE[key] = (dc / n[:, None], 1.0 / n)
  return _RAY_CACHE[key]


def pixel_rays(extri, K, height, width):
  """Rays through pixel centres (j + 0.5, i + 0.5). -> (origin [3] float64, dirs [H*W, 3]
  float32 unit, world; zscale [H*W] float64 = camera z per unit of ray length)."""
  extri = np.asarray(extri, np.float64)
  K = np.asarray(K, np.float64)
  R, t = extri[:3, :3], extri[:3, 3]
  dc, zscale = _camera_rays(K, height, width)
  dw = (dc @ R).astype(np.float32)  # R^T applied to row vectors
  return -R.T @ t, dw, zscale
