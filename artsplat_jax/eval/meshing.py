"""Surfaces for evaluation: TSDF fusion of rendered depth, surface sampling (and, re-exported
from `geometry.surfaces`, the opacity-density mesher that export also uses).

Two ways to get a mesh (numpy + scikit-image marching cubes, host side):

* `tsdf_fusion(depths, ...)`: truncated signed distance fusion of depth maps (the protocol used by
  ArtGS / ScrewSplat for Gaussians: render each part's depth from many cameras, fuse, extract the
  zero level set). Pixels without depth count as free space, which carves the volume.
* `density_mesh(means, scales, opacities)`: splat opacity into a voxel grid, blur by the
  typical Gaussian size and extract an iso-surface (used for URDF link meshes and as a
  fallback). It lives in `geometry.surfaces` so that export (infer) does not import eval; it is
  re-exported here for the old import path.

Frames/units: whatever the inputs use (canonical normalized frame in this project).
"""

from __future__ import annotations

import numpy as np
import trimesh

from artsplat_jax.geometry.surfaces import density_mesh, marching_cubes_mesh

__all__ = ["tsdf_fusion", "density_mesh", "sample_surface"]


def tsdf_fusion(
  depths: np.ndarray,
  extrinsics: np.ndarray,
  intrinsics: np.ndarray,
  bounds: np.ndarray,
  resolution: int = 64,
  trunc_voxels: float = 4.0,
  pixel_centers: bool = True,
) -> trimesh.Trimesh:
  """Fuse z-depth maps into a TSDF and extract its zero level set.

  Args:
    depths: [C, H, W] camera z-depth; <= 0 or non-finite = no surface (free space).
    extrinsics: [C, 3, 4] world-to-camera (OpenCV). intrinsics: [C, 3, 3] pixels.
    bounds: [2, 3] min/max corner of the volume (world units).
    resolution: voxels along the longest side.
    trunc_voxels: truncation distance in voxels (ScrewSplat: 4).
    pixel_centers: True if pixel (i, j) has its centre at (j + 0.5, i + 0.5) (rasterizer
      convention); False for the integer-index convention.
  Returns:
    trimesh.Trimesh (empty if no surface was seen).
  """
  depths = np.asarray(depths, np.float64)
  if depths.ndim != 3:
    raise ValueError(f"tsdf_fusion: depths must be [C, H, W], got {depths.shape}")
  c_, h_, w_ = depths.shape
  extrinsics = np.asarray(extrinsics, np.float64).reshape(c_, 3, 4)
  intrinsics = np.asarray(intrinsics, np.float64).reshape(c_, 3, 3)
  lo, hi = np.asarray(bounds, np.float64)
  if not (hi > lo).all():
    raise ValueError(f"tsdf_fusion: bounds must have max > min per axis, got {bounds}")
  voxel = float((hi - lo).max() / resolution)
  dims = np.maximum(np.ceil((hi - lo) / voxel).astype(int) + 1, 2)
  grid = np.stack(
    np.meshgrid(*[lo[i] + voxel * np.arange(dims[i]) for i in range(3)], indexing="ij"), -1
  ).reshape(-1, 3)
  trunc = trunc_voxels * voxel
  tsdf = np.zeros(grid.shape[0])
  weight = np.zeros(grid.shape[0])
  behind = np.zeros(grid.shape[0], bool)
  off = 0.5 if pixel_centers else 0.0
  for c in range(c_):
    R, t = extrinsics[c, :, :3], extrinsics[c, :, 3]
    pc = grid @ R.T + t
    z = pc[:, 2]
    front = z > 1e-6
    zs = np.where(front, z, 1.0)
    u = intrinsics[c, 0, 0] * pc[:, 0] / zs + intrinsics[c, 0, 2] - off
    v = intrinsics[c, 1, 1] * pc[:, 1] / zs + intrinsics[c, 1, 2] - off
    j, i = np.round(u).astype(np.int64), np.round(v).astype(np.int64)
    inside = front & (j >= 0) & (j < w_) & (i >= 0) & (i < h_)
    d = np.zeros_like(z)
    d[inside] = depths[c, i[inside], j[inside]]
    has = inside & np.isfinite(d) & (d > 0)
    sdf = np.where(has, d - z, trunc)  # empty pixel: free space along the whole ray
    use = inside & (sdf > -trunc)  # far behind the surface: unobserved
    behind |= inside & has & ~use
    val = np.clip(sdf / trunc, -1.0, 1.0)
    tsdf[use] += val[use]
    weight[use] += 1.0
  # Never inside a truncation band: interior (behind a surface in some view) or empty space.
  vol = np.where(weight > 0, tsdf / np.maximum(weight, 1), np.where(behind, -1.0, 1.0))
  vol = vol.reshape(tuple(dims))
  return marching_cubes_mesh(vol, 0.0, lo, voxel)


def sample_surface(mesh: trimesh.Trimesh, n: int, seed: int = 0) -> np.ndarray:
  """n area-weighted surface samples [n, 3] of a mesh ([0, 3] for an empty mesh)."""
  if mesh is None or len(mesh.faces) == 0:
    return np.zeros((0, 3))
  pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
  return np.asarray(pts)
