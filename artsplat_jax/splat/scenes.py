"""Synthetic Gaussian scenes for the rasterizer's tests and benchmarks (numpy, seeded).

The benchmark scene of issue #3: N Gaussians uniform in a 53-degree frustum at depths 2-6,
per-axis scales log-uniform in [0.015, 0.06], random rotations, opacity sigmoid(N(0, 1)),
SH degree 4, camera at the origin looking down +z, f = W, centred principal point.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Scene(NamedTuple):
  """Arguments of `splat.render` for one camera (float32 numpy arrays)."""

  means: np.ndarray  # [N, 3] world
  quats: np.ndarray  # [N, 4] (w, x, y, z), unit
  scales: np.ndarray  # [N, 3] std devs
  opacities: np.ndarray  # [N]
  sh: np.ndarray  # [N, K, 3]
  viewmat: np.ndarray  # [4, 4] world -> camera (identity: camera at the origin)
  K: np.ndarray  # [3, 3] pixels

  def args(self):
    """Positional arguments of `render` (before height, width)."""
    return (self.means, self.quats, self.scales, self.opacities, self.sh, self.viewmat, self.K)


def frustum_scene(
  n: int,
  width: int,
  height: int,
  *,
  seed: int = 0,
  fov_deg: float = 53.0,
  depth_range=(2.0, 6.0),
  scale_range=(0.015, 0.06),
  sh_degree: int = 4,
  sh_std: float = 0.3,
  dtype=np.float32,
) -> Scene:
  """The issue-#3 benchmark scene (defaults), or a variant with other ranges.

  The frustum half-angle tan(fov/2) applies to x and to y scaled by height / width, so the
  Gaussians fill the image for non-square sizes too. sh: DC uniform in [-0.5, 0.5] (colours in
  [0, 1] before view dependence), higher coefficients N(0, sh_std^2).
  """
  rng = np.random.default_rng(seed)
  tan = np.tan(np.deg2rad(fov_deg) / 2.0)
  z = rng.uniform(*depth_range, n)
  x = rng.uniform(-1.0, 1.0, n) * tan * z
  y = rng.uniform(-1.0, 1.0, n) * tan * z * (height / width)
  means = np.stack([x, y, z], -1)
  q = rng.normal(size=(n, 4))
  quats = q / np.linalg.norm(q, axis=-1, keepdims=True)
  scales = np.exp(rng.uniform(np.log(scale_range[0]), np.log(scale_range[1]), (n, 3)))
  opacities = 1.0 / (1.0 + np.exp(-rng.normal(size=n)))
  k = (sh_degree + 1) ** 2
  sh = rng.normal(size=(n, k, 3)) * sh_std
  sh[:, 0, :] = rng.uniform(-0.5, 0.5, (n, 3)) / 0.28209479177387814
  K = np.array([[width, 0.0, width / 2.0], [0.0, width, height / 2.0], [0.0, 0.0, 1.0]])
  return Scene(*(np.asarray(a, dtype) for a in (means, quats, scales, opacities, sh, np.eye(4), K)))


def orbit_viewmat(angle: float, height: float = 0.0, target=(0.0, 0.0, 4.0)) -> np.ndarray:
  """World -> camera [4, 4] of a camera rotated by `angle` (rad) about the y axis through
  `target`, looking at it (OpenCV axes), moved up by `height` (world -y)."""
  c, s = np.cos(angle), np.sin(angle)
  rot_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
  target = np.asarray(target, float)
  center = target + rot_y @ (np.array([0.0, 0.0, 0.0]) - target) + np.array([0, -height, 0])
  fwd = target - center
  fwd /= np.linalg.norm(fwd)
  right = np.cross(np.array([0.0, 1.0, 0.0]), fwd)  # camera +y is world +y (down)
  right /= np.linalg.norm(right)
  down = np.cross(fwd, right)
  rot = np.stack([right, down, fwd])  # rows: camera axes in world coords
  vm = np.eye(4)
  vm[:3, :3] = rot
  vm[:3, 3] = -rot @ center
  return vm.astype(np.float32)
