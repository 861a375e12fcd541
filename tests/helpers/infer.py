"""Synthetic per-pixel predictions for the infer/eval/export tests (no model, no dataset).

An object = a static square plate (base) plus a door hinged on a vertical line (revolute) and,
optionally, a drawer sliding along -z (prismatic), observed in 2 states. The "pixels" are sample
points on the parts at each state, laid out as [S, V, H, W] arrays so they look like model output.
"""

import numpy as np

REV_AXIS = np.array([0.0, 1.0, 0.0])
REV_PIVOT = np.array([0.25, 0.0, 0.0])  # closest point to the origin (axis ⟂ pivot)
PRI_AXIS = np.array([0.0, 0.0, -1.0])
THETA = (0.2, 0.9)  # door angle per state (rad)
DISP = (0.05, 0.2)  # drawer displacement per state


def rot(axis, angle):
  a = axis / np.linalg.norm(axis)
  k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
  return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def part_points(part, value, n, rng, center=np.array([0.0, 0.0, 2.0])):
  """n surface samples of `part` (0 base, 1 door, 2 drawer) at joint value `value`."""
  u, v = rng.uniform(-1, 1, (2, n))
  if part == 0:  # plate in the z = const plane, x in [-0.6, 0.2]
    p = np.stack([-0.2 + 0.4 * u, 0.3 * v, np.zeros(n)], -1)
  elif part == 1:  # door: plate from the hinge towards +x, closed at theta = 0
    p = np.stack([0.25 + 0.15 * (u + 1), 0.3 * v, np.zeros(n)], -1) - REV_PIVOT
    p = p @ rot(REV_AXIS, value).T + REV_PIVOT
  else:  # drawer box face below the plate
    p = np.stack([-0.2 + 0.15 * u, -0.45 + 0.1 * v, np.zeros(n)], -1) + value * PRI_AXIS
  return p + center


def synthetic_preds(n_per_part=600, with_drawer=True, seed=0, views=2):
  """Predictions-like dict, leading [S=2, V, H, W] with H*W*V = 3 * n_per_part."""
  rng = np.random.default_rng(seed)
  center = np.array([0.0, 0.0, 2.0])
  parts = [0, 1, 2] if with_drawer else [0, 1]
  s_, v_ = 2, views
  per_img = n_per_part * len(parts) // v_
  h_ = int(np.sqrt(per_img))
  w_ = per_img // h_
  npix = v_ * h_ * w_
  means = np.zeros((s_, npix, 3), np.float32)
  jm = np.zeros((s_, npix, 11), np.float32)
  label = np.zeros((s_, npix), np.int32)
  for s in range(s_):
    chunks = np.array_split(np.arange(npix), len(parts))
    for part, ids in zip(parts, chunks):
      value = {0: 0.0, 1: THETA[s], 2: DISP[s]}[part]
      means[s, ids] = part_points(part, value, ids.size, rng, center)
      label[s, ids] = part
      jm[s, ids, part] = 1.0
      if part == 1:
        jm[s, ids, 3:6], jm[s, ids, 6:9], jm[s, ids, 9] = REV_AXIS, REV_PIVOT + center, value
      elif part == 2:
        jm[s, ids, 3:6], jm[s, ids, 10] = PRI_AXIS, value
  shp = (s_, v_, h_, w_)
  colors = np.where(
    label[..., None] == 0,
    [0.8, 0.2, 0.2],
    np.where(label[..., None] == 1, [0.2, 0.8, 0.2], [0.2, 0.2, 0.8]),
  )
  sh = np.zeros((s_, npix, 1, 3), np.float32)
  sh[:, :, 0] = (colors - 0.5) / 0.28209479177387814
  quats = np.zeros((s_, npix, 4), np.float32)
  quats[..., 0] = 1.0
  ext = np.tile(np.eye(3, 4, dtype=np.float32), (s_, v_, 1, 1))
  K = np.tile(np.array([[100.0, 0, 32], [0, 100, 32], [0, 0, 1]], np.float32), (s_, v_, 1, 1))
  return dict(
    gaussians=dict(
      means=means.reshape(shp + (3,)),
      quats=quats.reshape(shp + (4,)),
      scales=np.full(shp + (3,), 0.01, np.float32),
      opacities=np.full(shp, 0.9, np.float32),
      sh=sh.reshape(shp + (1, 3)),
    ),
    merge_conf=np.zeros(shp, np.float32),
    joint_map=jm.reshape(shp + (11,)),
    extrinsics=ext,
    intrinsics=K,
    label=label.reshape(shp),
  )


def point_like_splats(size: int, focal: float, depth: float = 2.0):
  """One near-point Gaussian (std 1e-5, opacity 0.99, black) per pixel centre of a size²
  camera with focal `focal` px and the principal point at the centre, `depth` units in front
  of it, like a downsampled model's splats: only the rasterizer's dilation gives them area.
  Returns (dict of the Gaussian fields [N], K [3, 3] in the pixel-centre convention)."""
  c = size / 2
  j, i = np.meshgrid(np.arange(size) + 0.5, np.arange(size) + 0.5)
  rays = np.stack([(j - c) / focal, (i - c) / focal, np.ones_like(j)], -1).reshape(-1, 3)
  n = rays.shape[0]
  splats = dict(
    means=(depth * rays).astype(np.float32),
    quats=np.tile(np.float32([1, 0, 0, 0]), (n, 1)),
    scales=np.full((n, 3), 1e-5, np.float32),
    opacities=np.full(n, 0.99, np.float32),
    sh=np.full((n, 1, 3), -1.0, np.float32),  # black on the white background
  )
  return splats, np.array([[focal, 0, c], [0, focal, c], [0, 0, 1]], np.float32)
