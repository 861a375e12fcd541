"""Axis overlays: each input image with the predicted joint axes drawn on it (PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from artsplat_jax.geometry.joints import joint_info
from artsplat_jax.infer.export.animation import to_uint8
from artsplat_jax.infer.reconstruction import Reconstruction

__all__ = ["axis_segment", "write_axis_overlays"]

_PART_COLORS = [
  (230, 25, 75),
  (60, 180, 75),
  (0, 130, 200),
  (245, 130, 48),
  (145, 30, 180),
  (70, 240, 240),
  (240, 50, 230),
  (210, 245, 60),
]


def axis_segment(recon: Reconstruction, part, state: int):
  """3D end points [2,3] of a drawn axis: through the part's centroid (prismatic) or pivot
  line point nearest the part's centroid (revolute), +- half the part's extent."""
  sel = (recon.part == part.index) & (recon.state == state)
  if not sel.any():
    sel = recon.part == part.index
  pts = recon.means[sel]
  c = pts.mean(0)
  a = np.asarray(part.axis, float)
  if joint_info(part.joint_type).has_pivot:
    c = part.pivot + ((c - part.pivot) @ a) * a
  half = max(float(np.ptp(pts @ a)) * 0.6, 0.05)
  return np.stack([c - half * a, c + half * a])


def write_axis_overlays(out_dir, recon: Reconstruction, images) -> list:
  """PNGs `axes_s{s}_v{v}.png`: each input image with the predicted axes drawn on it.

  images: [S,V,H,W,3] in [0,1] (the images the reconstruction was made from).
  """
  from PIL import Image, ImageDraw

  out_dir = Path(out_dir)
  out_dir.mkdir(parents=True, exist_ok=True)
  images = np.asarray(images)
  paths = []
  for s in range(images.shape[0]):
    for v in range(images.shape[1]):
      im = Image.fromarray(to_uint8(images[s, v]))
      draw = ImageDraw.Draw(im)
      E, K = recon.extrinsics[s, v].astype(float), recon.intrinsics[s, v].astype(float)
      for p in recon.parts:
        seg = axis_segment(recon, p, s)
        pc = seg @ E[:, :3].T + E[:, 3]
        if (pc[:, 2] <= 1e-6).any():
          continue
        # K uses the pixel-centre (+0.5) convention; PIL's integer coordinates are
        # pixel centres, hence the -0.5.
        uv = (pc[:, :2] / pc[:, 2:]) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]] - 0.5
        col = _PART_COLORS[(p.index - 1) % len(_PART_COLORS)]
        draw.line([tuple(uv[0]), tuple(uv[1])], fill=col, width=3)
        draw.text(tuple(uv[1] + 3), f"{p.index}{joint_info(p.joint_type).symbol}", fill=col)
      path = out_dir / f"axes_s{s}_v{v}.png"
      im.save(path)
      paths.append(path)
  return paths
