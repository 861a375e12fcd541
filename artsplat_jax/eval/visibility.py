"""Which target-view pixels show surface that some input view sees (from GT depth).

Whole-view PSNR (the paper's protocol) also scores surface that no input image shows (the
protocol's targets reach elevation 90°, the inputs only 60°), which no reconstruction from the
inputs can get right. The seen-pixel PSNR restricts the score to what the inputs determine:

  a target pixel (i, j) is *seen* when its GT depth is > 0 (foreground) and its surface point X
  (unprojected through the pixel centre (j + 0.5, i + 0.5)) lands, in at least one input view
  of the same state, inside the image, in front of the camera, at a foreground pixel whose GT
  depth agrees with X's camera z within `rel_tol` (not occluded there).

Background pixels are never "seen" (they have no surface); whole-view PSNR covers them.
All inputs are numpy, in one frame (the example's canonical frame), K in the rasterizer's
pixel-centre convention.
"""

from __future__ import annotations

import numpy as np


def pixel_points(depth, extri, K):
  """World points [V, H, W, 3] of pixel centres from camera-z depth [V, H, W] (float64)."""
  depth = np.asarray(depth, np.float64)
  V, H, W = depth.shape
  j, i = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
  K = np.asarray(K, np.float64)
  x = (j[None] - K[:, 0, 2, None, None]) / K[:, 0, 0, None, None]
  y = (i[None] - K[:, 1, 2, None, None]) / K[:, 1, 1, None, None]
  cam = np.stack([x, y, np.ones_like(x)], -1) * depth[..., None]  # [V, H, W, 3]
  E = np.asarray(extri, np.float64)
  R, t = E[:, :3, :3], E[:, :3, 3]
  return np.einsum("vji,vhwj->vhwi", R, cam - t[:, None, None, :])  # Rᵀ (X_c − t)


def seen_mask(
  target_depth, target_extri, target_K, input_depth, input_extri, input_K, rel_tol: float = 0.03
) -> np.ndarray:
  """Boolean [T, H, W]: target pixels whose surface an input view sees (module docstring).

  target_depth [T, H, W], target_extri [T, 3, 4], target_K [T, 3, 3]; input_* the same for the
  V input views of the same state (input depth may have another H, W).
  """
  td = np.asarray(target_depth)
  fg = td > 0
  X = pixel_points(td, target_extri, target_K)[fg]  # [n, 3]
  seen = np.zeros(len(X), bool)
  idep = np.asarray(input_depth, np.float64)
  _, h, w = idep.shape
  for d, E, K in zip(idep, np.asarray(input_extri, np.float64), np.asarray(input_K, np.float64)):
    pc = X @ E[:3, :3].T + E[:3, 3]
    z = pc[:, 2]
    front = z > 1e-9
    zs = np.where(front, z, 1.0)
    u = K[0, 0] * pc[:, 0] / zs + K[0, 2]
    v = K[1, 1] * pc[:, 1] / zs + K[1, 2]
    col, row = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    inside = front & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    dv = np.where(inside, d[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)], 0.0)
    seen |= inside & (dv > 0) & (np.abs(dv - z) <= rel_tol * z)
  out = np.zeros(td.shape, bool)
  out[fg] = seen
  return out
