"""Viewpoint bins (geometry/view_bins.py, `model.camera_view_bins`, `losses.pose_bins_loss`): the
angles of look-at cameras, soft targets, decoding one mode, the loss and the model wiring."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artsplat_jax.data import cameras
from artsplat_jax.geometry import view_bins as vb
from artsplat_jax.losses import pose_bins_loss


def _angle_deg(Ra, Rb):
  c = (np.trace(np.einsum("...ij,...kj->...ik", Ra, Rb), axis1=-2, axis2=-1) - 1) / 2
  return np.degrees(np.arccos(np.clip(c, -1, 1)))


def test_angles_and_rotation_match_the_data_cameras():
  rng = np.random.default_rng(0)
  el, az = rng.uniform(0, 85, 64), rng.uniform(-180, 180, 64)
  E = cameras.look_at(el, az, rng.uniform(1, 3, 64))
  a, e = vb.view_angles(jnp.asarray(E[:, :3, :3]))
  np.testing.assert_allclose(np.degrees(np.asarray(e)), el, atol=1e-3)
  np.testing.assert_allclose(np.angle(np.exp(1j * (np.asarray(a) - np.radians(az)))), 0, atol=1e-5)
  R = vb.look_at_rotation(jnp.radians(az), jnp.radians(el))
  np.testing.assert_allclose(np.asarray(R), E[:, :3, :3], atol=1e-5)


def test_targets_are_distributions_peaked_at_the_true_bin_and_circular():
  a = jnp.radians(jnp.array([-179.0, 0.5, 179.0]))
  e = jnp.radians(jnp.array([-5.0, 44.0, 89.0]))
  ta, te = vb.bin_targets(a, e, 36, 9, sigma=1.0)
  np.testing.assert_allclose(np.asarray(ta.sum(-1)), 1, rtol=1e-6)
  np.testing.assert_allclose(np.asarray(te.sum(-1)), 1, rtol=1e-6)
  assert list(np.asarray(ta.argmax(-1))) == [0, 18, 35]
  assert list(np.asarray(te.argmax(-1))) == [0, 4, 8]
  # -179° and 179° are 2° apart: each spreads credit onto the other end of the circle.
  assert float(ta[0, 35]) > 0.1 and float(ta[2, 0]) > 0.1
  one_hot = vb.bin_targets(a, e, 36, 9, sigma=0.0)[0]
  assert np.allclose(np.asarray(one_hot).max(-1), 1.0, atol=1e-6)


def test_decoding_reads_one_mode_and_is_within_a_bin():
  rng = np.random.default_rng(1)
  el, az = rng.uniform(2, 88, 100), rng.uniform(-180, 180, 100)
  a, e = jnp.radians(az), jnp.radians(el)
  ta, te = vb.bin_targets(a, e, 36, 9, sigma=0.5)
  R = vb.bins_to_rotation(jnp.log(ta + 1e-12), jnp.log(te + 1e-12))
  err = _angle_deg(np.asarray(R), np.asarray(vb.look_at_rotation(a, e)))
  assert err.max() < 10.0  # the bins are 10° wide
  # Two equal modes (front / back): the decoded azimuth is one of them, never their mean.
  la = jnp.full((36,), -20.0).at[0].set(0.0).at[18].set(0.0)
  da, _ = vb.bins_to_angles(la, jnp.zeros(9))
  centres = np.degrees(np.asarray(vb.bin_centres(36, 9)[0]))
  assert (
    min(abs(float(np.degrees(da)) - centres[0]), abs(float(np.degrees(da)) - centres[18])) < 1e-3
  )
  # jit / vmap, and no NaN on flat logits
  f = jax.jit(jax.vmap(vb.bins_to_rotation))
  out = f(jnp.zeros((4, 36)), jnp.zeros((4, 9)))
  assert np.isfinite(np.asarray(out)).all()


class _P:
  def __init__(self, la, le):
    self.view_logits_az, self.view_logits_el = la, le


def test_loss_prefers_the_right_bins_and_names_what_is_missing():
  E = jnp.asarray(cameras.look_at(np.array([[20.0, 50.0]]), np.array([[30.0, -120.0]]), 2.0))
  E = E.reshape(1, 2, 3, 4)
  a, e = vb.view_angles(E[..., :3, :3])
  ta, te = vb.bin_targets(a, e, 36, 9, 1.0)
  good = pose_bins_loss(_P(10 * ta, 10 * te), {"object_extrinsics": E})
  bad = pose_bins_loss(_P(10 * jnp.roll(ta, 18, -1), 10 * te[..., ::-1]), {"object_extrinsics": E})
  assert float(good["pose_bins"]) < float(bad["pose_bins"])
  assert float(good["pose_bins"]) == pytest.approx(
    float(good["pose_bins_az"] + good["pose_bins_el"]), rel=1e-6
  )
  g = jax.grad(lambda la: pose_bins_loss(_P(la, te), {"object_extrinsics": E})["pose_bins"])(
    jnp.zeros_like(ta)
  )
  assert float(jnp.abs(g).sum()) > 0
  with pytest.raises(ValueError, match="camera_view_bins"):
    pose_bins_loss(_P(None, None), {"object_extrinsics": E})
  with pytest.raises(ValueError, match="object_extrinsics"):
    pose_bins_loss(_P(ta, te), {})


def _bins_model_run(**overrides):
  """The tiny 56² conv-stem model with (12, 4) viewpoint bins and `overrides`, run on 2 × 2
  random frames; checks what every readout must give (logit shapes, the last object-frame
  rotation equal to the bins' look-at rotation) and returns (cfg, params, predictions)."""
  from artsplat_jax.geometry import quat_to_rotmat, xyzw_to_wxyz
  from artsplat_jax.model import ModelConfig, apply, init

  cfg = ModelConfig.tiny(
    img_size=56,
    patch_size=8,
    patch_embed="conv_stem",
    camera_object_frame=True,
    camera_view_bins=(12, 4),
    use_gaussian_head=False,
    use_joint_head=False,
    **overrides,
  )
  graphdef, params = init(cfg, seed=0)
  imgs = jnp.asarray(np.random.default_rng(0).uniform(size=(2, 2, 56, 56, 3)).astype(np.float32))
  p = apply(graphdef, params, imgs)
  assert p.view_logits_az.shape == (2, 2, 12) and p.view_logits_el.shape == (2, 2, 4)
  R_obj = vb.bins_to_rotation(p.view_logits_az, p.view_logits_el)  # [S, V, 3, 3]
  R_last = quat_to_rotmat(xyzw_to_wxyz(p.pose_enc_object_list[-1, ..., 3:7]))
  np.testing.assert_allclose(np.asarray(R_last), np.asarray(R_obj), atol=1e-5)
  return cfg, params, p


def test_model_with_view_bins_composes_relative_cameras_from_the_bins():
  from artsplat_jax.model.artsplat import group_of
  from artsplat_jax.model.config import ModelConfig as MC

  with pytest.raises(ValueError, match="camera_view_bins"):
    MC.tiny(camera_view_bins=(36, 9))  # needs camera_object_frame
  cfg, params, p = _bins_model_run()
  assert params["view_bins_head"]["weight"].shape == (cfg.token_dim, 16)
  assert group_of("view_bins_head/weight", cfg) == "camera"  # trained with the camera head
  # relative to frame 0, frame 0 is the identity
  np.testing.assert_allclose(np.asarray(p.extrinsics[0, 0, :, :3]), np.eye(3), atol=1e-5)


def test_token_readout_of_the_bins_sees_where_things_are_in_the_frame():
  """camera_view_bins_readout="tokens": the logits depend on the frame's patch tokens by
  position (moving content within the frame changes them even with the camera features fixed),
  the head is in the camera group, and a grid other than the one it was built for is an error."""
  from flax import nnx

  from artsplat_jax.model import ModelConfig
  from artsplat_jax.model.artsplat import group_of
  from artsplat_jax.model.heads.view_bins import ViewBinsTokenHead

  with pytest.raises(ValueError, match="camera_view_bins_readout"):
    ModelConfig.tiny(camera_view_bins_readout="tokens")  # needs bins
  with pytest.raises(ValueError, match="camera_view_bins_readout"):
    ModelConfig.tiny(
      camera_object_frame=True, camera_view_bins=(12, 4), camera_view_bins_readout="pixels"
    )
  cfg, params, p = _bins_model_run(camera_view_bins_readout="tokens")
  vb_params = params["view_bins_head"]
  assert vb_params["spatial"]["weight"].shape == (49 * 16, 256)
  assert vb_params["out"]["weight"].shape == (256, 16)
  assert group_of("view_bins_head/spatial/weight", cfg) == "camera"
  assert np.isfinite(np.asarray(p.view_logits_az)).all()

  head = ViewBinsTokenHead(8, 4, 5, rngs=nnx.Rngs(0), token_channels=2, hidden=6)
  rng = np.random.default_rng(1)
  tok = jnp.asarray(rng.normal(size=(1, 4, 8)).astype(np.float32))
  feats = jnp.asarray(rng.normal(size=(1, 8)).astype(np.float32))
  a = head(tok, feats)
  b = head(tok[:, ::-1], feats)  # the same tokens at other positions
  # (small init: compare relative to the logits' own size, far above fp32 rounding)
  assert a.shape == (1, 5) and float(jnp.abs(a - b).max()) > 1e-3 * float(jnp.abs(a).max())
  g = jax.grad(lambda t: head(t, feats).sum())(tok)
  assert np.isfinite(np.asarray(g)).all() and float(jnp.abs(g).sum()) > 0
  with pytest.raises(ValueError, match="patch tokens per frame"):
    head(tok[:, :3], feats)
