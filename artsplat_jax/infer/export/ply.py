"""3DGS PLY (the INRIA layout, with an optional per-Gaussian part label): write and read.

Frames and units: the canonical frame of the first input camera (OpenCV axes: x right, y down,
z forward), lengths in normalized units (divided by r̄), angles in radians.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement

from artsplat_jax.geometry.gaussians import Gaussians, as_gaussians

__all__ = ["write_ply", "read_ply"]

_PLY_SH_DEGREE = 3  # the INRIA layout stores degree <= 3 (16 coefficients per channel)


def _logit(p):
  p = np.clip(np.asarray(p, np.float64), 1e-6, 1 - 1e-6)
  return np.log(p / (1 - p))


def write_ply(path, gaussians: Gaussians | dict) -> Path:
  """Write Gaussians as a binary little-endian 3DGS PLY in the INRIA layout.

  Properties: x y z, nx ny nz (zeros), f_dc_0..2, f_rest_0..44 (degree 3, channel-major:
  f_rest_{c*15 + k-1} = coefficient k of channel c), opacity (logit), scale_0..2 (log of the
  std devs), rot_0..3 (w x y z, unit). SH beyond degree 3 is dropped; missing degrees are 0.
  With a `part` label, one more property `part` follows rot_3: the Gaussian's part label
  (0 = static base, k = part k of joints.json), stored as float32 like every other property so
  readers that assume a uniform float layout still parse the file (3DGS viewers ignore
  properties they do not know).

  Args:
    gaussians: `geometry.Gaussians` (means [N,3], quats [N,4] wxyz, scales [N,3],
      opacities [N], sh [N,K,3], optional part [N] int), or a dict of those fields.
  """
  gaussians = as_gaussians(gaussians)
  means = np.asarray(gaussians.means, np.float32).reshape(-1, 3)
  n = means.shape[0]
  sh = np.asarray(gaussians.sh, np.float32).reshape(n, -1, 3)
  k = (_PLY_SH_DEGREE + 1) ** 2
  full = np.zeros((n, k, 3), np.float32)
  full[:, : min(k, sh.shape[1])] = sh[:, :k]
  quats = np.asarray(gaussians.quats, np.float64).reshape(n, 4)
  quats = quats / np.maximum(np.linalg.norm(quats, axis=-1, keepdims=True), 1e-12)
  scales = np.asarray(gaussians.scales, np.float64).reshape(n, 3)
  names = (
    ["x", "y", "z", "nx", "ny", "nz"]
    + [f"f_dc_{i}" for i in range(3)]
    + [f"f_rest_{i}" for i in range(3 * (k - 1))]
    + ["opacity"]
    + [f"scale_{i}" for i in range(3)]
    + [f"rot_{i}" for i in range(4)]
  )
  cols = [
    means,
    np.zeros((n, 3)),
    full[:, 0, :],
    full[:, 1:, :].transpose(0, 2, 1).reshape(n, -1),
    _logit(gaussians.opacities).reshape(n, 1),
    np.log(np.maximum(scales, 1e-12)),
    quats,
  ]
  if gaussians.part is not None:
    names.append("part")
    cols.append(np.asarray(gaussians.part).reshape(n, 1))
  data = np.concatenate([np.asarray(c, np.float32).reshape(n, -1) for c in cols], 1)
  arr = np.empty(n, dtype=[(nm, "f4") for nm in names])
  for i, nm in enumerate(names):
    arr[nm] = data[:, i]
  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  PlyData([PlyElement.describe(arr, "vertex")], text=False).write(str(path))
  return path


def read_ply(path) -> Gaussians:
  """Read a 3DGS PLY (INRIA layout) back into activated parameters.

  Returns `geometry.Gaussians` [N] (means [N,3], quats [N,4] wxyz unit, scales [N,3],
  opacities [N], sh [N,K,3], and part [N] int32 if the file has our `part` property, else None)
  with K = 1 + (number of f_rest fields) / 3, numpy.
  """
  v = PlyData.read(str(path))["vertex"].data
  names = v.dtype.names
  for req in ("x", "y", "z", "f_dc_0", "opacity", "scale_0", "rot_0"):
    if req not in names:
      raise ValueError(f"read_ply: {path} lacks the 3DGS property {req!r}")
  n = v.shape[0]
  col = lambda nm: np.asarray(v[nm], np.float32)  # noqa: E731
  rest = sorted((nm for nm in names if nm.startswith("f_rest_")), key=lambda s: int(s[7:]))
  k = 1 + len(rest) // 3
  sh = np.zeros((n, k, 3), np.float32)
  sh[:, 0] = np.stack([col(f"f_dc_{i}") for i in range(3)], -1)
  if rest:
    sh[:, 1:] = np.stack([col(nm) for nm in rest], -1).reshape(n, 3, k - 1).transpose(0, 2, 1)
  quats = np.stack([col(f"rot_{i}") for i in range(4)], -1)
  quats /= np.maximum(np.linalg.norm(quats, axis=-1, keepdims=True), 1e-12)
  return Gaussians(
    means=np.stack([col("x"), col("y"), col("z")], -1),
    quats=quats,
    scales=np.exp(np.stack([col(f"scale_{i}") for i in range(3)], -1)),
    opacities=1.0 / (1.0 + np.exp(-col("opacity"))),
    sh=sh,
    part=np.rint(col("part")).astype(np.int32) if "part" in names else None,
  )
