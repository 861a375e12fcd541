"""Voxel merge of per-pixel Gaussians (AnySplat-style per-voxel softmax of a confidence).

Host-side post-processing (numpy / scipy.sparse): it runs once per reconstruction on up to
8 x 448^2 points, and a sorted-key + sparse-matrix formulation is several times faster on CPU
than XLA segment ops with a static worst-case segment count.

Every point carries a `group` (the articulation state it was observed in). Points are merged only
with points of the same group: a part seen in state A and in state B sits at two different poses,
and averaging them would produce ghost Gaussians that belong to neither pose. Keeping the birth
state per merged Gaussian is also what the articulation transform needs (DESIGN decision 4: a
Gaussian born in state s is moved by theta* - theta_bar^(s)).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse

__all__ = ["MergeResult", "voxel_keys", "voxel_merge"]


@dataclasses.dataclass(frozen=True)
class MergeResult:
  """Output of `voxel_merge` (M = number of occupied (group, voxel) cells).

  points   [M, 3]  softmax-weighted mean position (same frame/units as the input points)
  features [M, F]  softmax-weighted mean of the input features
  group    [M]     int32 group (birth state) of the voxel
  count    [M]     int32 number of input points merged into the voxel
  source   [N']    int64 index of the voxel each *kept* input point went to (-1 if dropped)
  """

  points: np.ndarray
  features: np.ndarray
  group: np.ndarray
  count: np.ndarray
  source: np.ndarray


def voxel_keys(points: np.ndarray, voxel_size: float) -> np.ndarray:
  """Integer voxel coordinates round(p / voxel_size) (AnySplat's keying).

  Args:
    points: [N, 3] float, any frame; `voxel_size` is in the same units.
  Returns:
    [N, 3] int64.
  """
  if not voxel_size > 0:
    raise ValueError(f"voxel_keys: voxel_size must be > 0, got {voxel_size}")
  return np.floor(np.asarray(points, np.float64) / voxel_size + 0.5).astype(np.int64)


def voxel_merge(
  points: np.ndarray,
  features,
  conf: np.ndarray,
  voxel_size: float = 0.003,
  group: np.ndarray | None = None,
  valid: np.ndarray | None = None,
) -> MergeResult:
  """Merge points that fall into the same voxel (and group) by a softmax of `conf`.

  Within a voxel v: w_i = exp(c_i - max_v c) / (sum_v exp(c_j - max_v c) + 1e-6) (AnySplat's
  epsilon), merged point = sum w_i p_i, merged feature = sum w_i f_i. With AnySplat's raw
  (pre-activation) Gaussian channels as features this reproduces its voxelization; any other
  per-point quantity (joint map channels, activated parameters) can ride along in `features`.

  Args:
    points: [N, 3] float positions (canonical normalized world in this project).
    features: [N, F] float per-point features, or a list of [N, F_i] arrays (merged with the
      same weights; avoids concatenating large arrays).
    conf: [N] float merge-confidence logits.
    voxel_size: voxel edge length in the units of `points` (DESIGN: 0.003 normalized units).
    group: [N] int, points of different groups never merge (default: all in group 0).
    valid: [N] bool, points to use (default: all finite points).
  Returns:
    MergeResult. Voxels are ordered by (group, key); `source` maps each input point to its voxel.
  """
  points = np.asarray(points)
  as_list = isinstance(features, (list, tuple))
  feats = [np.asarray(f) for f in features] if as_list else [np.asarray(features)]
  conf = np.asarray(conf)
  if points.ndim != 2 or points.shape[-1] != 3:
    raise ValueError(f"voxel_merge: points must be [N, 3], got {points.shape}")
  n = points.shape[0]
  for f in feats:
    if f.ndim != 2 or f.shape[0] != n:
      raise ValueError(f"voxel_merge: features must be [N={n}, F], got {f.shape}")
  if conf.shape != (n,):
    raise ValueError(f"voxel_merge: conf must be [N={n}], got {conf.shape}")
  group = np.zeros(n, np.int64) if group is None else np.asarray(group, np.int64)
  if group.shape != (n,):
    raise ValueError(f"voxel_merge: group must be [N={n}], got {group.shape}")
  if group.size and group.min() < 0:
    raise ValueError("voxel_merge: group ids must be >= 0")
  keep = np.isfinite(points).all(-1) & np.isfinite(conf)
  if valid is not None:
    valid = np.asarray(valid, bool)
    if valid.shape != (n,):
      raise ValueError(f"voxel_merge: valid must be [N={n}], got {valid.shape}")
    keep &= valid
  idx = np.flatnonzero(keep)
  source = np.full(n, -1, np.int64)
  if idx.size == 0:
    empty = [np.zeros((0, f.shape[1]), f.dtype) for f in feats]
    return MergeResult(
      np.zeros((0, 3), points.dtype),
      empty if as_list else empty[0],
      np.zeros(0, np.int32),
      np.zeros(0, np.int32),
      source,
    )

  keys = voxel_keys(points[idx], voxel_size)
  keys -= keys.min(0)
  span = keys.max(0) + 1
  g = group[idx]
  # One int64 key per (group, voxel); the product of the spans fits easily in int64 for any
  # scene of a few hundred voxels per side.
  if float(np.prod(span.astype(np.float64))) * (g.max() + 1) > 2**62:
    raise ValueError("voxel_merge: scene extent / voxel_size too large for int64 keys")
  flat = ((g * span[0] + keys[:, 0]) * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
  order = np.argsort(flat, kind="stable")
  sk = flat[order]
  is_start = np.empty(sk.shape, bool)
  is_start[0] = True
  np.not_equal(sk[1:], sk[:-1], out=is_start[1:])
  starts = np.flatnonzero(is_start)
  m = starts.size
  seg = np.cumsum(is_start) - 1  # voxel id of each sorted point

  c = conf[idx][order].astype(np.float64)
  cmax = np.maximum.reduceat(c, starts)
  e = np.exp(c - cmax[seg])
  denom = np.add.reduceat(e, starts) + 1e-6
  w = (e / denom[seg]).astype(np.float32)

  # Rows are voxels, columns the original point indices (kept ones only), CSR straight from
  # the sorted order: no COO sort and no gathered copy of the (large) feature arrays.
  indptr = np.append(starts, order.size).astype(np.int64)
  wmat = scipy.sparse.csr_matrix((w, idx[order], indptr), shape=(m, n))

  def apply(x):
    x = x if x.dtype == np.float32 else x.astype(np.float32)
    return np.asarray(wmat @ x)

  merged_points = apply(points)
  merged = [apply(f) for f in feats]
  counts = np.diff(indptr).astype(np.int32)
  src_kept = np.empty(idx.size, np.int64)
  src_kept[order] = seg
  source[idx] = src_kept
  return MergeResult(
    points=merged_points,
    features=merged if as_list else merged[0],
    group=g[order][starts].astype(np.int32),
    count=counts,
    source=source,
  )
