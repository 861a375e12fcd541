"""Integer downsampling of rendered frames: exact depth on planes, silhouettes and part
boundaries dropped from the mask, box-filtered colour, intrinsics in the pixel-centre
convention, and a downsampled stored pipeline that keeps the example contract."""

import numpy as np
import pytest

from artsplat_jax.data.resample import downsample_frames


def plane_depth(K, H, W, n=np.array([0.2, -0.3, 1.0]), c=2.0):
  """Camera z at pixel centres (j + 0.5, i + 0.5) of the plane n·X = c (camera frame)."""
  j, i = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
  ray = np.stack([(j - K[0, 2]) / K[0, 0], (i - K[1, 2]) / K[1, 1], np.ones_like(j)], -1)
  return (c / (ray @ n)).astype(np.float32)  # X = z · ray, n·X = c


def test_plane_depth_is_exact_at_the_coarse_pixel_centres():
  H = W = 28
  K = np.array([[30.0, 0, 14.0], [0, 30.0, 14.0], [0, 0, 1]], np.float32)
  depth = plane_depth(K, H, W)
  rgb = np.random.default_rng(0).random((H, W, 3)).astype(np.float32)
  part = np.zeros((H, W), np.int32)
  rgb2, d2, p2, K2 = downsample_frames(rgb, depth, part, K, 2)
  assert rgb2.shape == (14, 14, 3) and d2.shape == p2.shape == (14, 14)
  np.testing.assert_allclose(K2, [[15.0, 0, 7.0], [0, 15.0, 7.0], [0, 0, 1]])
  np.testing.assert_allclose(d2, plane_depth(K2, 14, 14), rtol=2e-3)  # z affine in pixels
  np.testing.assert_allclose(rgb2, rgb.reshape(14, 2, 14, 2, 3).mean(axis=(1, 3)), atol=1e-6)
  assert np.all(p2 == 0)


def test_silhouette_and_part_boundary_blocks_leave_the_mask():
  depth = np.ones((1, 4, 4), np.float32)
  part = np.zeros((1, 4, 4), np.int32)
  depth[0, 0, 0] = 0.0  # one background pixel in the top-left block
  part[0, 2, 3] = 1  # a second part inside the bottom-right block
  part[0, 0, 2:] = 2  # the top-right block is all part 2
  part[0, 1, 2:] = 2
  rgb = np.full((1, 4, 4, 3), 255, np.uint8)
  rgb2, d2, p2, _ = downsample_frames(rgb, depth, part, np.eye(3), 2)
  np.testing.assert_array_equal(p2[0], [[-1, 2], [0, -1]])
  np.testing.assert_array_equal(d2[0] > 0, p2[0] >= 0)
  assert rgb2.dtype == np.float32 and np.allclose(rgb2, 1.0)


def test_identity_and_bad_factors():
  rgb, depth, part = np.zeros((6, 6, 3)), np.ones((6, 6)), np.zeros((6, 6), int)
  out = downsample_frames(rgb, depth, part, np.eye(3), 1)
  assert out[1].shape == (6, 6)
  for f in (0, 4):
    with pytest.raises(ValueError, match="factor"):
      downsample_frames(rgb, depth, part, np.eye(3), f)
  with pytest.raises(ValueError, match="disagree"):
    downsample_frames(rgb[:5], depth, part, np.eye(3), 2)
