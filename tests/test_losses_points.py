"""The optional point-map loss (VGGT's regression loss with the normal term): zero at the GT,
exact values on a hand-built case, invariance of the normal term to scale, finite gradients on
empty masks and degenerate maps, and how compute_losses switches it on and off."""

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import pytest
from helpers.losses import loss_cfg, make_example, perfect_preds

from artsplat_jax import geometry as geo
from artsplat_jax.losses import compute_losses, points_loss
from artsplat_jax.losses.points import normal_loss, point_map_normals

S, V, H, W = 2, 2, 14, 14


def cfg():
  return ml_collections.ConfigDict(
    dict(gamma=1.0, alpha=0.2, quantile=0.98, min_elements=1000, normal_scales=3)
  )


def bumpy_points(seed=0):
  """A non-planar surface z = 2 + 0.1 sin(x) cos(y) per frame, as [S, V, H, W, 3]."""
  j, i = np.meshgrid(np.arange(W), np.arange(H))
  x, y = (j - W / 2) * 0.1, (i - H / 2) * 0.1
  z = 2.0 + 0.1 * np.sin(3 * x + seed) * np.cos(2 * y)
  p = np.stack([x, y, z], -1).astype(np.float32)
  return jnp.asarray(np.broadcast_to(p, (S, V, H, W, 3)))


def test_zero_at_gt_with_unit_confidence():
  pts = bumpy_points()
  mask = jnp.ones((S, V, H, W), bool)
  out = points_loss(
    dict(world_points=pts, world_points_conf=jnp.ones((S, V, H, W))),
    dict(points=pts, mask=mask),
    cfg(),
  )
  for k in ("points_conf", "points_reg", "points_normal", "points"):
    assert abs(float(out[k])) < 1e-6, (k, out[k])


def test_constant_offset_regression_value_and_normals_unchanged():
  pts = bumpy_points()
  mask = jnp.ones((S, V, H, W), bool).at[:, :, 0].set(False)
  off = jnp.array([0.3, 0.0, 0.4])  # |off| = 0.5 on every pixel
  conf = jnp.full((S, V, H, W), 2.0)
  out = points_loss(
    dict(world_points=pts + off, world_points_conf=conf), dict(points=pts, mask=mask), cfg()
  )
  np.testing.assert_allclose(out["points_reg"], 0.5, rtol=1e-5)
  np.testing.assert_allclose(out["points_conf"], 0.5 * 2.0 - 0.2 * np.log(2.0), rtol=1e-5)
  assert abs(float(out["points_normal"])) < 1e-5  # a translation keeps every normal


def test_normals_of_a_plane_and_scale_invariance():
  j, i = np.meshgrid(np.arange(8.0), np.arange(6.0))
  plane = jnp.asarray(np.stack([j, i, np.full_like(j, 3.0)], -1)[None], jnp.float32)
  n, v = point_map_normals(plane, jnp.ones((1, 6, 8), bool))
  assert n.shape == (4, 1, 4, 6, 3) and bool(jnp.all(v))
  # x right, y down: (up - c) x (left - c) = (0,-1,0) x (-1,0,0) = (0,0,-1), the same for all 4
  np.testing.assert_allclose(n, np.broadcast_to([0.0, 0.0, -1.0], n.shape), atol=1e-6)
  pts = bumpy_points()[0]
  m = jnp.ones(pts.shape[:-1], bool)
  assert abs(float(normal_loss(pts * 3.0, pts, m))) < 1e-5
  # a tilted surface does not match
  tilt = pts.at[..., 2].add(0.5 * pts[..., 0])
  assert float(normal_loss(tilt, pts, m)) > 0.01


def test_finite_gradients_empty_mask_and_degenerate_maps():
  pts = bumpy_points()
  conf = jnp.ones((S, V, H, W))
  for gt, mask in (
    (pts, jnp.zeros((S, V, H, W), bool)),  # empty mask
    (jnp.zeros_like(pts), jnp.ones((S, V, H, W), bool)),  # all points equal
    (pts, jnp.ones((S, V, H, W), bool)),
  ):  # pred == gt (zero residual)
    f = lambda p, c: points_loss(
      dict(world_points=p, world_points_conf=c), dict(points=gt, mask=mask), cfg()
    )["points"]
    val = f(pts, conf)
    g = jax.grad(f, (0, 1))(pts, conf)
    assert np.isfinite(float(val))
    assert all(np.all(np.isfinite(np.asarray(x))) for x in g)
  zero = jax.jit(
    lambda p: points_loss(
      dict(world_points=p, world_points_conf=conf),
      dict(points=pts, mask=jnp.zeros((S, V, H, W), bool)),
      cfg(),
    )["points"]
  )(pts)
  assert float(zero) == 0.0


def test_compute_losses_switches_points_on_and_off():
  b = make_example()
  p = perfect_preds(b)
  c = loss_cfg()
  c.points = cfg().to_dict()
  out = compute_losses(p, b, c)  # no weight: not computed, no point head needed
  assert "points" not in out
  c.weights.points = 1.0
  with pytest.raises(ValueError, match="use_point_head"):
    compute_losses(dict(p, world_points=None, world_points_conf=None), b, c)
  gt_pts = geo.unproject_depth(
    b["depth"].reshape(-1, H, W),
    b["extrinsics"].reshape(-1, 3, 4),
    b["intrinsics"].reshape(-1, 3, 3),
  ).reshape(S, V, H, W, 3)
  b = dict(b, points=gt_pts)
  p = dict(p, world_points=gt_pts + 0.1, world_points_conf=jnp.ones((S, V, H, W)))
  out = compute_losses(p, b, c)
  base = compute_losses(perfect_preds(b), b, loss_cfg())["total"]
  np.testing.assert_allclose(out["total"], base + out["points"], rtol=1e-5)
  np.testing.assert_allclose(out["points_reg"], 0.1 * np.sqrt(3), rtol=1e-4)
