"""Render a Reconstruction (at any articulation state) from any cameras with our rasterizer."""

from __future__ import annotations

import numpy as np

from artsplat_jax.geometry.gaussians import GAUSSIAN_FIELDS, Gaussians, as_gaussians
from artsplat_jax.infer.articulate_recon import articulate_to
from artsplat_jax.infer.reconstruction import Reconstruction
from artsplat_jax.splat import EPS2D

__all__ = ["grid_eps2d", "render_gaussians", "render_state"]


def render_gaussians(
  gaussians: Gaussians | dict,
  extrinsics: np.ndarray,
  intrinsics: np.ndarray,
  height: int,
  width: int,
  background=(1.0, 1.0, 1.0),
  batch: int = 4,
  eps2d: float = EPS2D,
) -> dict:
  """Render Gaussians from C cameras.

  Args:
    gaussians: `geometry.Gaussians` [N] (means [N,3], quats [N,4] wxyz, scales [N,3],
      opacities [N], sh [N,K,3]; `part` ignored), or a dict of those fields.
    extrinsics: [C,3,4] world-to-camera (OpenCV). intrinsics: [C,3,3] pixels, pixel centres at
      +0.5 (rasterizer convention).
    background: RGB in [0,1] (white by default, as the evaluation protocol).
    batch: cameras per rasterizer call (bounds memory).
    eps2d: the rasterizer's 2D dilation in px^2 (0.3 = gsplat / AnySplat, what predicted
      Gaussians are trained for).
  Returns:
    dict(color [C,H,W,3] clipped to [0,1], alpha [C,H,W], depth [C,H,W] (expected z, 0 where
    alpha < 1e-6)) as numpy float32.
  """
  from artsplat_jax import splat  # imported lazily: the rasterizer is heavy to import

  ext = np.asarray(extrinsics, np.float32).reshape(-1, 3, 4)
  Ks = np.asarray(intrinsics, np.float32).reshape(-1, 3, 3)
  c = ext.shape[0]
  view = np.tile(np.eye(4, dtype=np.float32), (c, 1, 1))
  view[:, :3, :] = ext
  gaussians = as_gaussians(gaussians)
  n = int(np.asarray(gaussians.means).shape[0])
  if n == 0:
    bg = np.broadcast_to(np.asarray(background, np.float32), (c, height, width, 3))
    z = np.zeros((c, height, width), np.float32)
    return dict(color=bg.copy(), alpha=z, depth=z.copy())
  args = [np.asarray(getattr(gaussians, k), np.float32) for k in GAUSSIAN_FIELDS]
  # Pad the Gaussians to a power-of-two count (opacity 0: no contribution) and the cameras to
  # whole batches, so calls with similar sizes reuse one compiled rasterizer.
  n_pad = max(1024, 1 << (n - 1).bit_length()) - n
  if n_pad:
    args = [np.concatenate([a, np.repeat(a[:1], n_pad, 0)]) for a in args]
    args[3][n:] = 0.0
    args[2][n:] = 1e-6
  c_pad = (-c) % batch if c > batch else 0
  if c_pad:
    view = np.concatenate([view, np.repeat(view[-1:], c_pad, 0)])
    Ks = np.concatenate([Ks, np.repeat(Ks[-1:], c_pad, 0)])
  colors, alphas, depths = [], [], []
  for s in range(0, c + c_pad, batch):
    out = splat.rasterize(
      Gaussians(*args),
      view[s : s + batch],
      Ks[s : s + batch],
      height,
      width,
      np.asarray(background, np.float32),
      eps2d=float(eps2d),
      retry=True,
    )
    a = np.asarray(out.alpha)
    colors.append(np.clip(np.asarray(out.color), 0.0, 1.0))
    alphas.append(a)
    depths.append(np.where(a > 1e-6, np.asarray(out.expected_depth), 0.0))
  return dict(
    color=np.concatenate(colors)[:c].astype(np.float32),
    alpha=np.concatenate(alphas)[:c].astype(np.float32),
    depth=np.concatenate(depths)[:c].astype(np.float32),
  )


def grid_eps2d(recon: Reconstruction, height: int, width: int) -> float:
  """The rasterizer dilation (px² of a height x width render) that keeps `recon`'s Gaussians
  as wide on screen as at its own image size (recon.height x recon.width, the model's grid).

  The model trained its Gaussians through renders at its own grid with `EPS2D` px² there; a
  downsampled model's are point-like and rely on that low-pass to fill a pixel. A render with
  k-times finer pixels (k² = (height·width) / (recon.height·recon.width), the camera's K scaled
  with it) needs EPS2D·k² for the same continuous image (the evaluation's target views of a 56²
  model on a 112² store: k = 2); at the reconstruction's own size this is EPS2D exactly.
  """
  own = max(int(recon.height), 1) * max(int(recon.width), 1)
  return float(EPS2D) * (int(height) * int(width)) / own


def render_state(
  recon: Reconstruction,
  target,
  extrinsics,
  intrinsics,
  height=None,
  width=None,
  background=(1.0, 1.0, 1.0),
  parts=None,
  eps2d=None,
) -> dict:
  """Articulate `recon` to `target` (see `articulate_to`) and render it from C cameras
  (extrinsics [C, 3, 4] w2c, intrinsics [C, 3, 3] pixels of a height x width grid; default
  size: the reconstruction's own). Returns `render_gaussians`' dict.

  parts: optional iterable of part ids (0 = base) to keep; others are muted (opacity 0 is
  dropped entirely), e.g. for per-part depth in TSDF meshing.
  eps2d: the rasterizer dilation in px²; None (default) = `grid_eps2d` (EPS2D at the
  reconstruction's own size, scaled with the pixel area for renders at another size, so a
  finer grid keeps the splats' coverage instead of showing the background through them).
  """
  g = articulate_to(recon, target)
  if parts is not None:
    keep = np.isin(recon.part, np.asarray(list(parts)))
    g = g.take(keep)
  h, w = height or recon.height, width or recon.width
  eps2d = grid_eps2d(recon, h, w) if eps2d is None else float(eps2d)
  return render_gaussians(g, extrinsics, intrinsics, h, w, background, eps2d=eps2d)
