"""Seen-pixel masks and the masked PSNR: a plane seen by an input view, occlusion and the
image border hide pixels, background is never seen; psnr_masked against a hand computation."""

import numpy as np
import pytest

from artsplat_jax.data import cameras
from artsplat_jax.eval.metrics import psnr, psnr_masked
from artsplat_jax.eval.visibility import pixel_points, seen_mask

H = W = 28
K = cameras.intrinsics(H, W, 50.0)


def plane_depth(extri, z0=0.0):
  """Camera z of the ground plane z = z0 (world) through every pixel centre (0 = missed)."""
  E = np.asarray(extri, np.float64)
  R, t = E[:3, :3], E[:3, 3]
  j, i = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
  ray_c = np.stack([(j - K[0, 2]) / K[0, 0], (i - K[1, 2]) / K[1, 1], np.ones_like(j)], -1)
  ray_w = ray_c @ R  # Rᵀ applied to row vectors
  o = -R.T @ t
  s = (z0 - o[2]) / ray_w[..., 2]  # X = o + s ray_w; camera z = s (ray_c has z = 1)
  return np.where(s > 0, s, 0.0)


def test_pixel_points_lie_on_the_plane():
  e = cameras.look_at([40.0], [10.0], 2.0)[0]
  d = plane_depth(e)
  X = pixel_points(d[None], e[None], K[None])[0]
  np.testing.assert_allclose(X[d > 0][:, 2], 0.0, atol=1e-9)


def test_same_camera_sees_everything_and_occluders_hide():
  e = cameras.look_at([40.0, 45.0], [10.0, 20.0], 2.0)
  dt, di = plane_depth(e[0]), plane_depth(e[1])
  m = seen_mask(dt[None], e[:1], K[None], dt[None], e[:1], K[None])
  np.testing.assert_array_equal(m[0], dt > 0)
  # a nearby input view sees most of the target's plane
  m = seen_mask(dt[None], e[:1], K[None], di[None], e[1:], K[None])
  assert 0.6 < m.mean() < 1.0
  # an occluder in front of the left half of the input view hides those surface points
  occ = di.copy()
  occ[:, : W // 2] *= 0.5
  m2 = seen_mask(dt[None], e[:1], K[None], occ[None], e[1:], K[None])
  assert m2.sum() < 0.7 * m.sum() and not np.any(m2 & ~m)
  # background in the input where the plane is: not seen; target background never seen
  m3 = seen_mask(dt[None], e[:1], K[None], np.zeros_like(di)[None], e[1:], K[None])
  assert not m3.any()
  td = dt.copy()
  td[:5] = 0.0
  assert not seen_mask(td[None], e[:1], K[None], dt[None], e[:1], K[None])[0, :5].any()


def test_camera_behind_sees_nothing():
  e = cameras.look_at([40.0], [10.0], 2.0)[0]
  back = e.copy()
  back[:3, :3] = -back[:3, :3]  # facing away, same centre: points behind it
  back[:3, 3] = -back[:3, :3] @ (-e[:3, :3].T @ e[:3, 3])
  d = plane_depth(e)
  assert not seen_mask(d[None], e[None], K[None], np.ones((1, H, W)), back[None], K[None]).any()


def test_psnr_masked_values():
  rng = np.random.default_rng(0)
  gt = rng.random((2, 8, 8, 3)).astype(np.float32)
  pred = gt.copy()
  pred[0, :4] += 0.1  # error only in the top half of view 0
  mask = np.zeros((2, 8, 8), bool)
  mask[0, :4] = True  # view 0: only erroneous pixels; view 1: empty
  mse = np.mean((np.clip(pred[0, :4], 0, 1) - gt[0, :4]) ** 2)
  out = psnr_masked(pred, gt, mask)
  np.testing.assert_allclose(out[0], -10 * np.log10(mse), rtol=1e-5)
  assert np.isnan(out[1])
  full = psnr_masked(pred, gt, np.ones((2, 8, 8), bool))
  np.testing.assert_allclose(full[0], psnr(pred[0], gt[0]), rtol=1e-4)
  assert float(psnr_masked(pred[0], gt[0], mask[0])) == pytest.approx(float(out[0]))
  with pytest.raises(ValueError, match="mask"):
    psnr_masked(pred, gt, mask[:, :4])
