"""Antialiased ground truth: k x k rays per pixel, box-filtered, around `render.render_frame`.

`render.render_frame` casts one ray through each pixel centre, so silhouettes and texture edges
are hard, aliased steps: a pixel is either all object or all background. A camera (and a
rasterizer of Gaussians) integrates over the pixel instead. `render_frame_aa` renders the same
camera at k x k the resolution (K scaled by k: sub-pixel (i', j') of pixel (i, j) has its centre at
((j + (j' + 0.5) / k), (i + (i' + 0.5) / k)) in the original pixels) and box-filters:

  * rgb: mean of the k^2 sub-ray colours, background white, i.e. the pixel's colour composited
    on white with its true fractional coverage;
  * coverage [H, W]: fraction of sub-rays that hit the object;
  * depth / part: NOT averaged (a mean depth across a silhouette is no surface). For odd k the
    centre sub-ray of each pixel is the pixel-centre ray of `render_frame` (sub-pixel k*j + k//2
    has its centre at k*(j + 0.5); with the builder's float32 K, k*K is exact in float64 and the
    ray directions come out bit-identical), so depth and part labels are those of the
    one-ray-per-pixel render unchanged, and `points` / masks derived from them are too. For even
    k there is no centre sub-ray and depth / part come from an extra `render_frame` call.

k = 1 is `render_frame` itself (plus coverage = the hit mask).
"""

from __future__ import annotations

import numpy as np

from artsplat_jax.data import render

__all__ = ["supersampled_intrinsics", "render_frame_aa", "raycast_views_aa"]


def supersampled_intrinsics(K, k: int) -> np.ndarray:
  """[3, 3] float64 intrinsics of the same camera at k x the resolution (rows 0, 1 times k)."""
  K = np.asarray(K, np.float64).copy()
  K[:2] *= float(k)
  return K


def _check_k(k) -> int:
  if int(k) != k or int(k) < 1:
    raise ValueError(f"antialias: supersampling factor must be a positive integer, got {k!r}")
  return int(k)


def render_frame_aa(obj_or_scene, s, extri, K, H: int, W: int, k: int = 3) -> dict:
  """`render.render_frame` with k x k box-filtered rays per pixel.

  Args: as `render.render_frame`, plus k (rays per pixel along each axis).
  Returns:
    dict(rgb [H, W, 3] float32 in [0, 1] (box filter of the sub-ray colours on white),
    depth [H, W] float32, part [H, W] int32 (of the pixel-centre ray, see module docstring),
    coverage [H, W] float32 in [0, 1] (fraction of sub-rays hitting the object)).
  """
  k = _check_k(k)
  H, W = int(H), int(W)
  scene = (
    obj_or_scene
    if isinstance(obj_or_scene, render.RenderScene)
    else render.build_scene(obj_or_scene, s)
  )
  if k == 1:
    out = render.render_frame(scene, None, extri, K, H, W)
    out["coverage"] = (out["part"] >= 0).astype(np.float32)
    return out
  big = render.render_frame(scene, None, extri, supersampled_intrinsics(K, k), H * k, W * k)
  rgb = big["rgb"].astype(np.float64).reshape(H, k, W, k, 3).mean(axis=(1, 3))
  cov = (big["part"] >= 0).reshape(H, k, W, k).mean(axis=(1, 3))
  if k % 2:
    c = k // 2
    depth = np.ascontiguousarray(big["depth"][c::k, c::k])
    part = np.ascontiguousarray(big["part"][c::k, c::k])
  else:
    centre = render.render_frame(scene, None, extri, K, H, W)
    depth, part = centre["depth"], centre["part"]
  return dict(rgb=rgb.astype(np.float32), depth=depth, part=part, coverage=cov.astype(np.float32))


def raycast_views_aa(obj_or_scene, s, extris, Ks, H, W, k: int = 3) -> dict:
  """render_frame_aa over views: extris [V, 3, 4], Ks [V, 3, 3] (or [3, 3]) -> dict of [V, ...]."""
  scene = (
    obj_or_scene
    if isinstance(obj_or_scene, render.RenderScene)
    else render.build_scene(obj_or_scene, s)
  )
  Ks = np.broadcast_to(np.asarray(Ks), (len(extris), 3, 3))
  outs = [render_frame_aa(scene, None, e, kk, H, W, k) for e, kk in zip(extris, Ks)]
  return {key: np.stack([o[key] for o in outs]) for key in outs[0]}
