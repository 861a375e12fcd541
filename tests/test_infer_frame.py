"""Frames: outputs in the predicted camera 0's frame (image 0's w2c exactly the identity), SH and
Gaussians turn with the frame (renders unchanged), up from roll-free cameras, viewing cameras."""

import numpy as np
from helpers.infer import synthetic_preds

from artsplat_jax import geometry
from artsplat_jax.data import cameras
from artsplat_jax.infer import frame
from artsplat_jax.infer.reconstruction import PostConfig, postprocess
from artsplat_jax.infer.rendering import render_gaussians
from artsplat_jax.splat.sh import sh_to_color


def _random_rigid(rng, angle_deg=20.0, shift=0.3):
  ax = rng.normal(size=3)
  ax /= np.linalg.norm(ax)
  R = np.asarray(
    geometry.rodrigues(ax.astype(np.float32), np.float32(np.radians(angle_deg))), np.float64
  )
  T = np.eye(4)
  T[:3, :3], T[:3, 3] = R, rng.uniform(-shift, shift, 3)
  return T


def _moved_preds(preds, W):
  """The same predictions expressed in another world, p' = W p (camera 0 no longer [I|0])."""
  R, t = W[:3, :3], W[:3, 3]
  out = {k: v for k, v in preds.items()}
  g = dict(preds["gaussians"])
  g["means"] = (preds["gaussians"]["means"] @ R.T + t).astype(np.float32)
  out["gaussians"] = g
  jm = preds["joint_map"].copy()
  jm[..., 3:6] = jm[..., 3:6] @ R.T
  rev = jm[..., 1] > 0.5
  jm[..., 6:9] = np.where(rev[..., None], jm[..., 6:9] @ R.T + t, 0.0)
  out["joint_map"] = jm.astype(np.float32)
  E = np.tile(np.eye(4), preds["extrinsics"].shape[:2] + (1, 1))
  E[..., :3, :] = preds["extrinsics"]
  out["extrinsics"] = (E @ np.linalg.inv(W))[..., :3, :].astype(np.float32)
  return out


def test_outputs_are_in_the_predicted_camera_0_frame():
  """A camera head whose camera 0 is off the identity (as real predictions are, by 0.2-2.9 deg
  and 0.007-0.035 units): the reconstruction is the one of the un-moved predictions, and image
  0's world-to-camera is exactly the identity."""
  rng = np.random.default_rng(3)
  base = synthetic_preds(n_per_part=300)
  ref = postprocess(base, PostConfig(voxel_size=None))
  W = _random_rigid(rng, angle_deg=2.9, shift=0.035)
  rec = postprocess(_moved_preds(base, W), PostConfig(voxel_size=None))
  assert np.array_equal(rec.extrinsics[0, 0], np.eye(3, 4, dtype=np.float32))
  np.testing.assert_allclose(rec.extrinsics, ref.extrinsics, atol=1e-5)
  np.testing.assert_allclose(rec.means, ref.means, atol=1e-5)
  assert len(rec.parts) == len(ref.parts) == 2
  np.testing.assert_array_equal(rec.part, ref.part)
  for a, b in zip(rec.parts, ref.parts):
    np.testing.assert_allclose(a.axis, b.axis, atol=1e-5)
    np.testing.assert_allclose(a.pivot, b.pivot, atol=1e-5)
    np.testing.assert_allclose(a.values, b.values, atol=1e-5)


def test_rotate_sh_turns_view_dependent_colour_with_the_frame():
  rng = np.random.default_rng(0)
  R = _random_rigid(rng, 70.0)[:3, :3]
  for k in (1, 4, 9, 16, 25):
    sh = rng.normal(size=(5, k, 3)).astype(np.float32) * 0.2
    d = rng.normal(size=(5, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    new = frame.rotate_sh(sh, R)
    a = np.asarray(sh_to_color(sh, d.astype(np.float32)))
    b = np.asarray(sh_to_color(new, (d @ R.T).astype(np.float32)))
    np.testing.assert_allclose(b, a, atol=2e-5, err_msg=f"K={k}")


def test_transformed_reconstruction_renders_the_same_images():
  rng = np.random.default_rng(1)
  rec = postprocess(synthetic_preds(n_per_part=300), PostConfig(voxel_size=None))
  q = rng.normal(size=(rec.num_gaussians, 4)).astype(np.float32)
  rec.quats = q / np.linalg.norm(q, axis=1, keepdims=True)
  rec.scales = rng.uniform(0.005, 0.03, (rec.num_gaussians, 3)).astype(np.float32)
  sh = np.zeros((rec.num_gaussians, 16, 3), np.float32)
  sh[:, 0] = rec.sh[:, 0]
  sh[:, 1:] = 0.3 * rng.normal(size=(rec.num_gaussians, 15, 3))
  rec.sh = sh
  # The synthetic parts are planes facing camera 0: spread the depths so that no two Gaussians
  # tie in the depth sort (a tie's order may flip with rounding in another frame).
  rec.means = rec.means + rng.normal(0, 0.02, rec.means.shape).astype(np.float32)
  T = _random_rigid(rng, 40.0, 0.5)
  moved = frame.transform_reconstruction(rec, T)
  ext = np.stack([rec.extrinsics[0, 0], rec.extrinsics[1, 1]]).copy()
  ext[1, 0, 3] = 0.15
  K = np.tile(np.array([[100, 0, 32], [0, 100, 32], [0, 0, 1]], np.float32), (2, 1, 1))
  E = np.tile(np.eye(4), (2, 1, 1))
  E[:, :3] = ext
  ext_new = (E @ np.linalg.inv(T))[:, :3].astype(np.float32)  # the same cameras, new frame
  np.testing.assert_allclose(moved.extrinsics[0, 0], ext_new[0], atol=1e-6)
  from artsplat_jax.infer.articulate_recon import articulate_to

  for t in (0.0, 1.0):
    a = render_gaussians(articulate_to(rec, t), ext, K, 64, 64)
    b = render_gaussians(articulate_to(moved, t), ext_new, K, 64, 64)
    assert a["alpha"].mean() > 0.05
    # float32 rounding of tiny (0.3 px) footprints: ~1e-3; a wrong SH rotation gives ~0.5
    np.testing.assert_allclose(b["color"], a["color"], atol=2e-3)
    np.testing.assert_allclose(b["alpha"], a["alpha"], atol=2e-3)


def test_up_is_orthogonal_to_every_roll_free_camera_x_axis():
  rng = np.random.default_rng(2)
  ext = cameras.look_at(rng.uniform(5, 60, 4), np.array([10.0, 100, 190, 280]), 2.0)
  W = _random_rigid(rng, 50.0, 1.0)  # the canonical frame: some camera's
  E = np.tile(np.eye(4), (4, 1, 1))
  E[:, :3] = ext
  ext_c = (E @ np.linalg.inv(W))[:, :3]
  up, source = frame.estimate_up(ext_c, center=W[:3, 3])  # object at the world origin
  np.testing.assert_allclose(up, W[:3, :3] @ [0, 0, 1.0], atol=1e-5)
  assert source == "cameras"
  # Nearly parallel x axes (a camera head that predicts one rotation): camera 0's up.
  same = np.repeat(ext_c[:1], 4, 0)
  up0, source = frame.estimate_up(same)
  assert source == "camera0"
  np.testing.assert_allclose(up0, -same[0, 1, :3], atol=1e-6)


def test_gravity_frame_puts_the_object_on_the_floor():
  rng = np.random.default_rng(4)
  rec = postprocess(synthetic_preds(n_per_part=300), PostConfig(voxel_size=None))
  ext = cameras.look_at(np.array([30.0, 40, 20, 50]), np.array([0.0, 90, 180, 270]), 2.0)
  W = _random_rigid(rng, 30.0, 0.5)
  E = np.tile(np.eye(4), (4, 1, 1))
  E[:, :3] = ext
  rec.extrinsics = (E @ np.linalg.inv(W))[:, :3].reshape(2, 2, 3, 4).astype(np.float32)
  rec.means = (rec.means - np.median(rec.means, 0) + W[:3, 3]).astype(np.float32)  # looked at
  g = frame.gravity_frame(rec)
  T = g["canonical_from_gravity"]
  np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
  np.testing.assert_allclose(T[:3, 2], W[:3, :3] @ [0, 0, 1.0], atol=1e-5)
  p_g = (rec.means - T[:3, 3]) @ T[:3, :3]
  assert abs(np.quantile(p_g[:, 2], 0.01)) < 1e-6 and np.median(p_g[:, 2]) > 0


def test_view_camera_reproduces_camera_0_and_looks_at_the_centre():
  rec = postprocess(synthetic_preds(n_per_part=300), PostConfig(voxel_size=None))
  c = frame.object_center(rec)
  up = frame.estimate_up(rec.extrinsics, c)[0]
  c0 = -rec.extrinsics[0, 0, :, :3].T @ rec.extrinsics[0, 0, :, 3]
  el0 = np.degrees(np.arcsin((c0 - c) @ up / np.linalg.norm(c0 - c)))
  ext, K = frame.view_camera(rec, [0.0, 90.0, 200.0], [el0, 30.0, -10.0])
  for e in ext:
    pc = e[:, :3] @ c + e[:, 3]
    np.testing.assert_allclose(pc[:2], 0.0, atol=1e-5)  # the centre on the axis
    assert pc[2] > 0
    assert abs(e[0, :3] @ up) < 1e-5  # no roll about up
    assert np.isclose(np.linalg.det(e[:, :3]), 1.0, atol=1e-5)
  # azimuth 0 at camera 0's elevation and distance: camera 0's centre
  np.testing.assert_allclose(-ext[0, :, :3].T @ ext[0, :, 3], c0, atol=1e-5)
  assert K.shape == (3, 3, 3)
