"""The paper's metrics (Sec. 4.1, following ScrewSplat; formulas from reference/eval_protocol.md).

* Chamfer distance CD(P, G) = mean_p min_g |p-g|^2 + mean_g min_p |p-g|^2 (squared, both
  directions averaged then summed) on point sets sampled from surfaces; CD-s / CD-m / CD-w are it
  on the static part, each movable part, and the whole object.
* Ang: sign-invariant angle between axes in degrees, in [0, 90] (revolute and prismatic).
* Pos: distance between the two axis lines (revolute only).
* PSNR = -10 log10(MSE) and SSIM (11x11 Gaussian window, sigma 1.5, k1 0.01, k2 0.03) on images in
  [0, 1] composited on white, via dm-pix.
Units: those of the inputs (normalized scene units in this project).
"""

from __future__ import annotations

import dm_pix
import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from artsplat_jax import geometry

__all__ = ["chamfer", "axis_angle_deg", "axis_position", "psnr", "ssim"]


def chamfer(pred: np.ndarray, gt: np.ndarray) -> float:
  """Squared Chamfer distance between point sets pred [N,3] and gt [M,3] (NaN if either is
  empty)."""
  pred = np.asarray(pred, np.float64).reshape(-1, 3)
  gt = np.asarray(gt, np.float64).reshape(-1, 3)
  if pred.shape[0] == 0 or gt.shape[0] == 0:
    return float("nan")
  d_pg = cKDTree(gt).query(pred, k=1)[0]
  d_gp = cKDTree(pred).query(gt, k=1)[0]
  return float(np.mean(d_pg**2) + np.mean(d_gp**2))


def axis_angle_deg(a_pred, a_gt) -> float:
  """Sign-invariant axis angle error in degrees (a and -a are the same axis)."""
  return float(
    geometry.axis_angle_error_deg(jnp.asarray(a_pred, jnp.float32), jnp.asarray(a_gt, jnp.float32))
  )


def axis_position(o_pred, a_pred, o_gt, a_gt) -> float:
  """Distance between the axis lines (o_pred, a_pred) and (o_gt, a_gt) (parallel lines: the
  distance of one origin from the other line)."""
  return float(
    geometry.line_distance(
      jnp.asarray(o_pred, jnp.float32),
      jnp.asarray(a_pred, jnp.float32),
      jnp.asarray(o_gt, jnp.float32),
      jnp.asarray(a_gt, jnp.float32),
    )
  )


def _check_images(fn, a, b):
  a, b = jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32)
  if a.shape != b.shape or a.ndim not in (3, 4) or a.shape[-1] != 3:
    raise ValueError(
      f"eval.metrics.{fn}: images must be equal-shape [H, W, 3] or [B, H, W, 3], got "
      f"{a.shape} and {b.shape}"
    )
  return (a[None], b[None]) if a.ndim == 3 else (a, b)


def psnr(pred, gt) -> np.ndarray:
  """PSNR in dB of images [..., H, W, 3] in [0, 1] (data range 1). -> [B] (or scalar)."""
  squeeze = np.asarray(pred).ndim == 3
  a, b = _check_images("psnr", pred, gt)
  out = np.asarray(dm_pix.psnr(jnp.clip(a, 0, 1), jnp.clip(b, 0, 1)))
  return out[0] if squeeze else out


def psnr_masked(pred, gt, mask) -> np.ndarray:
  """PSNR in dB over the pixels of `mask` [..., H, W] only (channel-mean squared error over the
  masked pixels, data range 1) of images [..., H, W, 3]. -> [B] (or scalar); NaN for a view
  with an empty mask (callers average with nanmean)."""
  squeeze = np.asarray(pred).ndim == 3
  a, b = _check_images("psnr_masked", pred, gt)
  m = np.asarray(mask, bool)
  m = m[None] if m.ndim == 2 else m
  if m.shape != a.shape[:-1]:
    raise ValueError(
      f"eval.metrics.psnr_masked: mask {m.shape} must be the images' [B, H, W] {a.shape[:-1]}"
    )
  se = np.mean((np.clip(np.asarray(a), 0, 1) - np.clip(np.asarray(b), 0, 1)) ** 2, axis=-1)
  n = m.sum(axis=(1, 2))
  mse = np.where(n > 0, (se * m).sum(axis=(1, 2)) / np.maximum(n, 1), np.nan)
  with np.errstate(divide="ignore", invalid="ignore"):
    out = -10.0 * np.log10(np.maximum(mse, 1e-10))
  return out[0] if squeeze else out


def ssim(pred, gt) -> np.ndarray:
  """SSIM (11x11 Gaussian, sigma 1.5, k1 .01, k2 .03, range 1) of images [..., H, W, 3]."""
  squeeze = np.asarray(pred).ndim == 3
  a, b = _check_images("ssim", pred, gt)
  out = np.asarray(
    dm_pix.ssim(
      jnp.clip(a, 0, 1),
      jnp.clip(b, 0, 1),
      max_val=1.0,
      filter_size=11,
      filter_sigma=1.5,
      k1=0.01,
      k2=0.03,
    )
  )
  return out[0] if squeeze else out
