"""Surfaces from Gaussian sets, host side (numpy, scipy, scikit-image, trimesh): the one part of
geometry that is not jnp (not jit-able); imported by its users, not by `geometry/__init__`.

* `density_mesh(means, scales, opacities)`: splat opacity into a voxel grid, blur by the typical
  Gaussian size and extract an iso-surface. No renderer needed; used for URDF / mesh export of
  part links (infer) and as a fallback mesher in evaluation (eval.protocol). It gives a closed
  shell around thin surfaces (offset by about one Gaussian size).
* `marching_cubes_mesh(volume, level, origin, voxel)`: the iso-surface extraction both use
  (eval.meshing.tsdf_fusion too).

Frames/units: whatever the inputs use (canonical normalized frame in this project).
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage
import trimesh
from skimage import measure

__all__ = ["density_mesh", "marching_cubes_mesh"]


def marching_cubes_mesh(volume, level, origin, voxel) -> trimesh.Trimesh:
  """Iso-surface `volume == level` of a grid [X, Y, Z] with spacing `voxel` whose first sample
  sits at `origin` [3] (world units) -> Trimesh; empty when the level is not crossed."""
  if not (volume.min() < level < volume.max()):
    return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
  verts, faces, _, _ = measure.marching_cubes(volume, level=level, spacing=(voxel,) * 3)
  return trimesh.Trimesh(verts + origin, faces, process=True)


def density_mesh(
  means: np.ndarray,
  scales: np.ndarray | None = None,
  opacities: np.ndarray | None = None,
  voxel: float | None = None,
  level: float = 0.5,
  max_resolution: int = 128,
) -> trimesh.Trimesh:
  """Iso-surface of a blurred opacity-occupancy grid of Gaussian centres.

  Args:
    means: [N, 3] centres. scales: [N, 3] std devs (sets the default voxel = 2 x median
      scale). opacities: [N] weights (default 1).
    voxel: grid spacing (world units); default from scales, at most `max_resolution` voxels
      along the longest side.
    level: iso-level as a fraction of the blurred peak of a fully opaque one-voxel sheet.
  Returns:
    trimesh.Trimesh (empty if fewer than 4 Gaussians).
  """
  means = np.asarray(means, np.float64).reshape(-1, 3)
  if means.shape[0] < 4:
    return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
  op = np.ones(means.shape[0]) if opacities is None else np.asarray(opacities, np.float64)
  lo, hi = means.min(0), means.max(0)
  extent = float((hi - lo).max()) + 1e-9
  if voxel is None:
    med = float(np.median(np.asarray(scales).max(-1))) if scales is not None else 0.0
    voxel = max(2.0 * med, extent / max_resolution)
  voxel = max(voxel, extent / max_resolution)
  pad = 3
  lo = lo - pad * voxel
  dims = np.ceil((hi - lo) / voxel).astype(int) + pad + 1
  idx = np.floor((means - lo) / voxel).astype(np.int64)
  grid = np.zeros(tuple(dims))
  np.add.at(grid, tuple(idx.T), np.clip(op, 0, 1))
  grid = np.minimum(grid, 1.0)  # occupancy, not a count: dense regions are not "thicker"
  sigma = 1.0
  blurred = scipy.ndimage.gaussian_filter(grid, sigma)
  # Reference level: the blurred peak of a one-voxel-thick opaque sheet (surfaces are what
  # Gaussians from depth maps sample), so the shell sits about one voxel off the surface.
  slab = np.zeros((9, 9, 9))
  slab[4] = 1.0
  peak = scipy.ndimage.gaussian_filter(slab, sigma, mode="nearest")[4, 4, 4]
  mesh = marching_cubes_mesh(blurred, level * peak, lo + 0.5 * voxel, voxel)
  return mesh
