"""Integer downsampling of rendered frames (a cheaper, lower-resolution training stage).

A frame rendered at H × W becomes H/f × W/f exactly, with no new rendering:
  rgb    box filter over each f × f block (the antialiased image of the coarser grid)
  mask   a coarse pixel is foreground only where its whole block is foreground and of one part
  depth  the block mean of camera z on those pixels (exact on planar faces: the coarse pixel's
         centre is the block centre, and z along the block is affine on a plane), 0 elsewhere
  part   the block's part label (-1 elsewhere)
  K      scaled by 1/f in both rows (pixel-centre convention: fine centre u = f(j + 0.5) maps
         to coarse u' = j + 0.5, so K' = diag(1/f, 1/f, 1) K)
Blocks that straddle a silhouette or a part boundary are dropped from the mask rather than
given a mixed depth, so every GT point stays on the surface.
"""

from __future__ import annotations

import numpy as np


def blocks(x, factor: int, channel_dims: int = 0):
  """The factor x factor pixel blocks of x [..., H, W, *c] (channel_dims = len(c) trailing
  per-pixel dims) -> [..., H/f, W/f, f*f, *c]; f must divide H and W."""
  f = int(factor)
  x = np.asarray(x)
  a = x.ndim - 2 - channel_dims  # axis of H
  lead, (H, W), c = x.shape[:a], x.shape[a : a + 2], x.shape[a + 2 :]
  x = x.reshape(lead + (H // f, f, W // f, f) + c)
  x = np.moveaxis(x, a + 1, a + 2)  # [..., h, w, f, f, *c]
  return x.reshape(lead + (H // f, W // f, f * f) + c)


def downsample_frames(rgb, depth, part, intrinsics, factor: int):
  """Downsample frames by an integer factor (module docstring).

  Args:
    rgb [..., H, W, 3] uint8 or float in [0, 1]; depth [..., H, W] camera z (0 = background);
    part [..., H, W] int (-1 or anything on background); intrinsics [..., 3, 3] pixels.
    factor: integer >= 1 dividing H and W.
  Returns:
    (rgb float32 [..., H/f, W/f, 3] in [0, 1], depth float32 [..., H/f, W/f],
     part int32 [..., H/f, W/f] (-1 off the mask), intrinsics float32 [..., 3, 3]).
  """
  f = int(factor)
  rgb, depth, part = np.asarray(rgb), np.asarray(depth, np.float32), np.asarray(part)
  H, W = depth.shape[-2:]
  if f < 1 or H % f or W % f:
    raise ValueError(f"downsample_frames: factor {factor} must be >= 1 and divide {H}x{W}")
  if rgb.shape[:-1] != depth.shape or part.shape != depth.shape:
    raise ValueError(
      f"downsample_frames: rgb {rgb.shape}, depth {depth.shape} and part {part.shape} disagree"
    )
  K = np.asarray(intrinsics, np.float32).copy()
  if rgb.dtype == np.uint8:
    rgb = rgb.astype(np.float32) / 255.0
  rgb = rgb.astype(np.float32)
  if f == 1:
    return rgb, depth, part.astype(np.int32), K
  rgb_c = blocks(rgb, f, 1).mean(axis=-2)
  d, p = blocks(depth, f), blocks(part, f)
  keep = np.all(d > 0, axis=-1) & np.all(p == p[..., :1], axis=-1)
  depth_c = np.where(keep, d.mean(axis=-1), 0.0).astype(np.float32)
  part_c = np.where(keep, p[..., 0], -1).astype(np.int32)
  K[..., :2, :] /= f
  return rgb_c.astype(np.float32), depth_c, part_c, K
