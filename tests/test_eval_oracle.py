"""Oracle mode (GT depth, cameras and joint maps through the same post-processing).

Default: one small object, motion only. Slow: the issue's floor on 20 held-out procedural
objects (Ang <= 1 deg, Pos <= 0.01, right part count on >= 95%, target-view PSNR >= 30 dB).
"""

import numpy as np
import pytest
from helpers.data import build_store

from artsplat_jax.data.pipeline import load_eval_example
from artsplat_jax.eval.protocol import EvalConfig, evaluate_reconstruction, evaluate_split
from artsplat_jax.infer.oracle import (
  ORACLE_EPS2D,
  ORACLE_POST,
  oracle_predictions,
  pixel_footprint_discs,
)
from artsplat_jax.infer.reconstruction import postprocess


def _oracle(ex):
  return postprocess(oracle_predictions(ex), ORACLE_POST), ORACLE_EPS2D


def _plane_view(ext, K, H, W, half=0.5):
  """Points / depth / mask of the square |x|, |y| <= half in the plane z = 0 seen by camera
  (ext [3, 4] w2c, K), rays through pixel centres."""
  R, t = ext[:, :3].astype(np.float64), ext[:, 3].astype(np.float64)
  c = -R.T @ t
  j, i = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
  d = np.stack([(j - K[0, 2]) / K[0, 0], (i - K[1, 2]) / K[1, 1], np.ones_like(j)], -1) @ R
  lam = -c[2] / d[..., 2]
  p = c + lam[..., None] * d
  mask = (lam > 0) & (np.abs(p[..., 0]) <= half) & (np.abs(p[..., 1]) <= half)
  depth = np.where(mask, (p @ R.T + t)[..., 2], 0.0)
  return np.where(mask[..., None], p, 0.0), depth, mask


def _discs(exts, K, H, W):
  views = [_plane_view(e, K, H, W) for e in exts]
  pts, depth, mask = (np.stack(x) for x in zip(*views))
  quats, scales = pixel_footprint_discs(pts, mask, depth, np.broadcast_to(K, (len(exts), 3, 3)))
  m = mask
  return dict(
    means=pts[m],
    quats=quats[m],
    scales=scales[m],
    opacities=np.ones(m.sum(), np.float32),
    sh=np.zeros((m.sum(), 1, 3), np.float32),
  )


def test_oracle_discs_tile_a_plane_without_holes_or_spill():
  """Footprint discs of a square plane: in their own view one layer is opaque inside and clear
  outside the silhouette; in views no input has, the discs of four input views together are
  (a single layer is not: ~0.68 mean alpha between its samples, so the oracle relies on the
  overlap of the input views)."""
  from scipy import ndimage

  from artsplat_jax.data import cameras
  from artsplat_jax.infer.rendering import render_gaussians

  H = W = 56
  K = cameras.intrinsics(H, W, 50.0).astype(np.float64)
  inputs = cameras.look_at(
    np.array([35.0, 50.0, 60.0, 75.0]), np.array([10.0, 100.0, 190.0, 280.0]), 1.8
  )
  novel = cameras.look_at(np.array([90.0, 45.0]), np.array([0.0, 235.0]), 1.8)
  # (discs, views, min / mean alpha inside, max alpha > 2 px outside, mean alpha of the ring
  # of background pixels touching the silhouette (true coverage there: ~0.1-0.25))
  cases = [
    (_discs(inputs[:1], K, H, W), inputs[:1], 0.99, 0.99, 0.01, 0.1),
    (_discs(inputs, K, H, W), novel, 0.9, 0.98, 0.06, 0.3),
  ]
  for g, views, lo, mean, halo, spill in cases:
    r = render_gaussians(g, views, np.broadcast_to(K, (len(views), 3, 3)), H, W, eps2d=ORACLE_EPS2D)
    for v, ext in enumerate(views):
      _, _, m = _plane_view(ext, K, H, W)
      inner = ndimage.binary_erosion(m, np.ones((3, 3)))
      ring = ndimage.binary_dilation(m, np.ones((3, 3))) & ~m
      far = ~ndimage.binary_dilation(m, np.ones((5, 5)))
      a = r["alpha"][v]
      assert inner.sum() > 200
      assert a[inner].min() > lo and a[inner].mean() > mean, (v, a[inner].min())  # holes
      assert a[far].max() < halo, (v, a[far].max())  # halo
      assert a[ring].mean() < spill, (v, a[ring].mean())  # spill


@pytest.fixture(scope="module")
def drawers(tmp_path_factory):
  """One chest of drawers (several parts) in the eval layout at 56²."""
  return load_eval_example(
    build_store(
      tmp_path_factory.mktemp("drawers") / "ds",
      test=1,
      size=56,
      seed=11,
      categories="chest_of_drawers",
    ),
    0,
  )


def test_renders_at_gt_cameras_take_the_examples_frame_size(drawers):
  # A model run at a lower resolution than the dataset (predict.fit_to_model) gives a
  # Reconstruction whose own image size is the model's; the GT cameras' intrinsics are in the
  # example's pixels, so target renders and the fused surfaces must use the example's size.
  import dataclasses

  from artsplat_jax.eval.protocol import appearance_metrics, geometry_metrics
  from artsplat_jax.infer.articulate_recon import articulate_to

  recon, eps = _oracle(drawers)
  small = dataclasses.replace(recon, height=recon.height // 2, width=recon.width // 2)
  posed = [articulate_to(recon, float(s)) for s in range(2)]
  full = appearance_metrics(recon, drawers, posed, eps)
  half = appearance_metrics(small, drawers, posed, eps)
  assert full["psnr"] > 15.0  # a real render (blank white: 6.6 dB)
  assert half["psnr_per_view"] == full["psnr_per_view"] and half["ssim"] == full["ssim"]
  from artsplat_jax.data.example import gt_part_meshes
  from artsplat_jax.eval.protocol import match_to_gt

  gts, matching = match_to_gt(recon, drawers)
  cfg = EvalConfig(n_points=2000, tsdf_resolution=32)
  kw = dict(gt_meshes=lambda s: gt_part_meshes(drawers, s))
  a = geometry_metrics(recon, drawers, posed, gts, matching, cfg, eps, **kw)
  b = geometry_metrics(small, drawers, posed, gts, matching, cfg, eps, **kw)
  assert a == b and np.isfinite(a["cd_w"])


def test_oracle_recovers_the_joints_of_a_multi_part_object(drawers):
  ex = drawers
  recon, _ = _oracle(ex)
  n_gt = int(np.sum(ex["part_valid"][1:] & (ex["joint_type"][1:] > 0)))
  assert n_gt >= 2
  res = evaluate_reconstruction(recon, ex, EvalConfig(geometry=False), eps2d=ORACLE_EPS2D)
  assert res["n_pred"] == res["n_gt"] == n_gt
  assert max(res["ang_per_part"]) < 0.1
  # Gaussians of each part born in state B and articulated to state A move exactly as the
  # matched GT joint moves them (labels, per-state values and the transform all agree).
  from artsplat_jax import geometry
  from artsplat_jax.eval.matching import JointSpec, match_parts
  from artsplat_jax.eval.protocol import gt_joints
  from artsplat_jax.infer.articulate_recon import articulate_to

  gts = gt_joints(ex)
  m = match_parts(
    [JointSpec(p.joint_type, p.axis, p.pivot, p.values) for p in recon.parts], [j for _, j in gts]
  )
  moved = articulate_to(recon, 0.0).means
  for i, j in m.pairs:
    k, spec = gts[j]
    sel = (recon.part == i + 1) & (recon.state == 1)
    if not sel.any() or not np.isfinite(recon.parts[i].values[0]):
      continue
    delta = ex["joint_value"][0, k] - ex["joint_value"][1, k]
    exp, _ = geometry.articulate(
      recon.means[sel],
      recon.quats[sel],
      spec.joint_type,
      spec.axis.astype(np.float32),
      spec.pivot.astype(np.float32),
      np.float32(delta),
    )
    err = np.linalg.norm(moved[sel] - np.asarray(exp), axis=-1)
    assert np.percentile(err, 95) < 1e-3, (k, np.percentile(err, 95))


@pytest.fixture(scope="module")
def oracle_results(tmp_path_factory):
  # antialiased GT (3 x 3 rays per pixel): the one-ray-per-pixel GT is itself ~29 dB from it
  root = build_store(
    tmp_path_factory.mktemp("oracle") / "ds", test=20, size=112, seed=11, supersample=3
  )
  examples = [load_eval_example(root, i) for i in range(20)]
  return evaluate_split(examples, _oracle, EvalConfig(geometry=False), progress=False)


@pytest.mark.slow
def test_oracle_motion_and_part_count_on_20_objects(oracle_results):
  agg = oracle_results["aggregates"]["all"]
  assert agg["objects"] == 20
  assert agg["ang"] <= 1.0
  assert agg["pos"] <= 0.01
  assert agg["count_accuracy"] >= 0.95


@pytest.mark.slow
@pytest.mark.xfail(
  strict=True,
  reason="not met: oracle target-view PSNR is ~25 dB at 112^2 "
  "against antialiased GT (Gaussian tails of the per-pixel discs past the "
  "silhouettes, surfaces no input view sees); see benchmarks/RESULTS.md",
)
def test_oracle_psnr_on_20_objects(oracle_results):
  assert oracle_results["aggregates"]["all"]["psnr"] >= 30.0


@pytest.mark.slow
@pytest.mark.xfail(
  strict=True,
  reason="not met: the oracle's seen-pixel PSNR is 23.2 dB on the "
  "20 antialiased test objects (whole-view 25.3 dB; 2026-12-17): foreground "
  "pixels are harder than the white background; see benchmarks/RESULTS.md",
)
def test_oracle_seen_pixel_psnr_on_20_objects(oracle_results):
  # over the surface some input view sees, the oracle's renders should be close to exact
  assert oracle_results["aggregates"]["all"]["psnr_seen"] >= 30.0


def test_camera_metrics_measure_the_input_camera_rotations(drawers):
  import dataclasses

  from artsplat_jax.eval.protocol import camera_metrics
  from artsplat_jax.geometry.rotation import rodrigues

  recon, _ = _oracle(drawers)
  exact = camera_metrics(recon, drawers)  # the oracle uses the GT cameras
  assert exact["rot"] < 1e-3 and len(exact["rot_per_frame"]) == 7
  assert 20.0 < exact["rot_identity"] < 180.0  # the inputs are spread over the hemisphere
  ext = np.array(recon.extrinsics, np.float64)
  # every camera collapsed onto camera 0: the error is the identity guess's
  collapsed = np.broadcast_to(np.eye(3, 4), ext.shape)
  got = camera_metrics(dataclasses.replace(recon, extrinsics=collapsed), drawers)
  assert abs(got["rot"] - exact["rot_identity"]) < 1e-6
  # frame 3 (state 0, view 3) turned by 30° about an arbitrary axis: only its error changes
  R = np.asarray(rodrigues(np.array([0.6, 0.0, 0.8]), np.array(np.radians(30.0))), np.float64)
  ext[0, 3, :, :3] = R @ ext[0, 3, :, :3]
  got = camera_metrics(dataclasses.replace(recon, extrinsics=ext), drawers)["rot_per_frame"]
  assert abs(got[2] - 30.0) < 1e-3 and max(got[:2] + got[3:]) < 1e-3
