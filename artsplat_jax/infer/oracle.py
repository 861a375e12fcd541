"""Oracle mode: ground-truth depth, cameras and joint maps through the same post-processing.

It bounds what the post-processing (merge, part discovery, articulation, rendering, metrics) can
achieve when the network is perfect, and isolates post-processing bugs from model errors.

Gaussians of the oracle: one per foreground pixel at its GT surface point (canonical normalized
frame), coloured by the input image (SH DC only), opacity 1. Each is a flat disc in the surface's
tangent plane whose extent covers the pixel's footprint on the surface (from the neighbouring
pixels' points), so the surface renders hole-free from other viewpoints, also where it is seen at
a grazing angle in the input view. Near silhouettes (a neighbour on another surface) the disc
falls back to an isotropic footprint z / f.
"""

from __future__ import annotations

import numpy as np

from artsplat_jax import geometry
from artsplat_jax.geometry.gaussians import Gaussians
from artsplat_jax.infer.parts import PartConfig
from artsplat_jax.infer.reconstruction import SH_C0, PostConfig

__all__ = ["ORACLE_POST", "ORACLE_EPS2D", "oracle_predictions", "pixel_footprint_discs"]

# GT joint values are exact per pixel, so parts sharing a joint line are separable by any value
# difference (the default gaps, and the value tolerances of the coincident-part merge, are sized
# for the noise of predicted joint maps).
ORACLE_POST = PostConfig(
  parts=PartConfig(
    split_gap=1e-4, split_gap_rad=1e-4, coincident_value=1e-4, coincident_value_rad=1e-4
  )
)
# The oracle's discs already cover the pixel footprint (>= 0.35 px std in their own view), so
# they need no screen-space low-pass: the rasterizer's 2D dilation only widens every disc's tail,
# and where the discs of several input views overlap (most of the surface) those tails add up
# past the silhouettes (measured: the mean alpha of the background pixels next to a target-view
# silhouette is 0.43 at 0.05 px^2 against a true coverage of ~0.1, and that ring held ~60% of the
# squared error). A tiny dilation remains only to keep the 2D covariance of discs seen edge-on
# well conditioned.
ORACLE_EPS2D = 0.01

_COVER = 0.35  # disc std dev per unit of pixel spacing (blur vs. holes; eps2d adds to it)
_THIN = 0.05  # normal-direction std dev relative to the in-plane footprint
_MAX_STRETCH = 4  # in-plane extent at most this many isotropic footprints (grazing angles)


def pixel_footprint_discs(points, mask, depth, intrinsics):
  """Per-pixel disc Gaussians covering each pixel's surface footprint.

  Args:
    points: [N, H, W, 3] surface points (any frame). mask: [N, H, W] bool foreground.
    depth: [N, H, W] camera z (same units as points). intrinsics: [N, 3, 3] pixels.
  Returns:
    (quats [N, H, W, 4] wxyz, scales [N, H, W, 3] std devs).
  """
  pts = np.asarray(points, np.float64)
  m = np.asarray(mask, bool)
  f = np.asarray(intrinsics, np.float64)[:, :2, :2].diagonal(axis1=1, axis2=2).mean(-1)
  iso = np.asarray(depth, np.float64) / f[:, None, None]  # [N, H, W] footprint z / f

  def diff(axis):
    fwd = np.roll(pts, -1, axis) - pts
    bwd = pts - np.roll(pts, 1, axis)
    okf = m & np.roll(m, -1, axis)
    okb = m & np.roll(m, 1, axis)
    # roll wraps around: the last row/column has no forward neighbour (and the first none
    # backward).
    edge_f = [slice(None)] * 3
    edge_f[axis] = -1
    okf[tuple(edge_f)] = False
    edge_b = [slice(None)] * 3
    edge_b[axis] = 0
    okb[tuple(edge_b)] = False
    lim = (_MAX_STRETCH * iso)[..., None]
    okf &= np.linalg.norm(fwd, axis=-1) < lim[..., 0]
    okb &= np.linalg.norm(bwd, axis=-1) < lim[..., 0]
    # Prefer the smaller step (the neighbour more likely on the same surface).
    nf, nb = np.linalg.norm(fwd, axis=-1), np.linalg.norm(bwd, axis=-1)
    use_f = okf & (~okb | (nf <= nb))
    d = np.where(use_f[..., None], fwd, np.where(okb[..., None], bwd, 0.0))
    return d, okf | okb

  du, oku = diff(2)  # along image columns
  dv, okv = diff(1)  # along image rows
  good = oku & okv
  n = np.cross(du, dv)
  nn = np.linalg.norm(n, axis=-1)
  good &= nn > 1e-12
  # Orthonormal frame (t1 along du, t2 in-plane, n normal).
  t1 = du / np.maximum(np.linalg.norm(du, axis=-1, keepdims=True), 1e-12)
  nz = n / np.maximum(nn[..., None], 1e-12)
  t2 = np.cross(nz, t1)
  su = np.linalg.norm(du, axis=-1)
  sv = np.abs(np.sum(dv * t2, -1))
  su = np.clip(su, iso, _MAX_STRETCH * iso)
  sv = np.clip(sv, iso, _MAX_STRETCH * iso)
  R = np.stack([t1, t2, nz], -1)  # columns: local axes in the world
  R = np.where(good[..., None, None], R, np.eye(3))
  scales = np.where(
    good[..., None],
    np.stack([_COVER * su, _COVER * sv, _THIN * np.minimum(su, sv)], -1),
    (_COVER * iso)[..., None] * np.ones(3),
  )
  quats = np.asarray(geometry.rotmat_to_quat(R.astype(np.float32)))
  return quats.astype(np.float32), scales.astype(np.float32)


def oracle_predictions(example: dict) -> dict:
  """Predictions-like dict from a dataset example (docs/INTERFACES.md layout, canonical frame).

  Uses `images`, `points`, `mask`, `depth`, `extrinsics`, `intrinsics`, `joint_map` (all
  leading [S, V]). Returns the fields `infer.reconstruction.postprocess` reads (`gaussians` a
  `geometry.Gaussians` [S,V,H,W] of numpy arrays), plus `valid` (= the GT foreground mask) so
  background pixels make no Gaussians.
  """
  for key in ("images", "points", "mask", "depth", "extrinsics", "intrinsics", "joint_map"):
    if key not in example:
      raise ValueError(f"oracle_predictions: example lacks {key!r}")
  pts = np.asarray(example["points"], np.float32)
  s_, v_, h_, w_ = pts.shape[:4]
  mask = np.asarray(example["mask"], bool)
  K = np.asarray(example["intrinsics"], np.float32)
  quats, scales = pixel_footprint_discs(
    pts.reshape(-1, h_, w_, 3),
    mask.reshape(-1, h_, w_),
    np.asarray(example["depth"], np.float32).reshape(-1, h_, w_),
    K.reshape(-1, 3, 3),
  )
  rgb = np.asarray(example["images"], np.float32)
  sh = ((rgb - 0.5) / SH_C0)[..., None, :]  # [S, V, H, W, 1, 3]
  shp = (s_, v_, h_, w_)
  return dict(
    gaussians=Gaussians(
      means=pts,
      quats=quats.reshape(shp + (4,)),
      scales=scales.reshape(shp + (3,)),
      opacities=np.where(mask, 1.0, 0.0).astype(np.float32),
      sh=sh,
    ),
    merge_conf=np.zeros(shp, np.float32),
    joint_map=np.asarray(example["joint_map"], np.float32),
    extrinsics=np.asarray(example["extrinsics"], np.float32),
    intrinsics=K,
    valid=mask,
  )
