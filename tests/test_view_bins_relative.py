"""Relative-azimuth bins (`model.camera_view_bins_relative`, geometry/view_bins.py
`relative_bin_targets` / `combine_relative_bins`, `losses.pose_bins_rel_loss`): the targets, the
joint reading that settles a frame's front/back ambiguity by its relation to frame 0, the loss
and the model wiring."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artsplat_jax.data import cameras
from artsplat_jax.geometry import view_bins as vb
from artsplat_jax.losses import pose_bins_rel_loss

A = 36


def _peak(bins, width=0.5, n=A):
  """Log-probabilities [n] with equal peaks at `bins`."""
  k = np.arange(n)
  d = np.min([np.minimum(np.abs(k - b), n - np.abs(k - b)) for b in bins], 0)
  return jnp.asarray(-0.5 * (d / width) ** 2, jnp.float32)


def test_relative_targets_are_peaked_at_the_difference_and_circular():
  rel = jnp.radians(jnp.array([0.0, 10.0, -10.0, 180.0, 359.0]))
  t = vb.relative_bin_targets(rel, A, sigma=1.0)
  np.testing.assert_allclose(np.asarray(t.sum(-1)), 1, rtol=1e-6)
  assert list(np.asarray(t.argmax(-1))) == [0, 1, 35, 18, 0]
  assert float(t[4, 35]) > 0.2  # 359° is 1° from 0°, credit on both sides


def test_a_bimodal_frame_takes_the_mode_its_relation_to_frame_0_agrees_with():
  # frame 0 sure at bin 5; frame 1 torn between bins 12 and 30 (front / back); the relative
  # head says +7 bins -> bin 12. Frame 2 sure at bin 20, relative agrees (+15).
  la = jnp.stack([_peak([5]), _peak([12, 30]), _peak([20])])
  lr = jnp.stack([_peak([0]), _peak([7]), _peak([15])])
  out = vb.combine_relative_bins(la, lr)
  assert out.shape == (3, A)
  assert list(np.asarray(out.argmax(-1))) == [5, 12, 20]
  # with the relative head saying +25 instead, the other mode wins
  out2 = vb.combine_relative_bins(la, lr.at[1].set(_peak([25])))
  assert int(out2[1].argmax()) == 30
  # read as angles: frame 1's azimuth is bin 12's centre, not the mean of the two modes
  az, _ = vb.bins_to_angles(out, jnp.zeros((3, 9)))
  centres = np.asarray(vb.bin_centres(A, 9)[0])
  np.testing.assert_allclose(np.asarray(az), centres[[5, 12, 20]], atol=1e-4)


def test_frame_0_is_chosen_jointly_and_flat_logits_stay_finite():
  # frame 0 slightly prefers bin 0 over bin 18; two other frames, sure of bins 9 and 27, both
  # say (relative +9) that frame 0 is at 18 -> the joint reading moves frame 0 to 18.
  la = jnp.stack([_peak([0]) + 0.0, _peak([9]), _peak([27])]).at[0, 18].add(-0.1)
  la = la.at[0].set(jnp.maximum(la[0], _peak([18]) - 0.1))
  lr = jnp.stack([_peak([0]), _peak([27]), _peak([9])])
  out = vb.combine_relative_bins(la, lr)
  assert int(out[0].argmax()) == 18
  f = jax.jit(jax.vmap(vb.combine_relative_bins))
  flat = f(jnp.zeros((2, 4, A)), jnp.zeros((2, 4, A)))
  assert np.isfinite(np.asarray(flat)).all()
  g = jax.grad(lambda x: vb.combine_relative_bins(x, lr).sum())(la)  # no gradient, no NaN
  assert np.isfinite(np.asarray(g)).all() and float(jnp.abs(g).sum()) == 0.0


class _P:
  def __init__(self, lr):
    self.view_logits_rel = lr


def test_loss_prefers_the_right_relative_bins_and_names_what_is_missing():
  E = jnp.asarray(
    cameras.look_at(np.array([[20.0, 50.0, 30.0]]), np.array([[30.0, -120.0, 95.0]]), 2.0)
  ).reshape(1, 3, 3, 4)
  az, _ = vb.view_angles(E[..., :3, :3])
  az = az.reshape(-1)
  t = vb.relative_bin_targets(az - az[0], A, 1.0).reshape(1, 3, A)
  good = pose_bins_rel_loss(_P(10 * t), {"object_extrinsics": E})["pose_bins_rel"]
  bad = pose_bins_rel_loss(_P(10 * jnp.roll(t, 18, -1)), {"object_extrinsics": E})["pose_bins_rel"]
  assert float(good) < float(bad)
  # frame 0's row does not count
  other0 = pose_bins_rel_loss(_P((10 * t).at[0, 0].set(0.0)), {"object_extrinsics": E})
  assert float(other0["pose_bins_rel"]) == pytest.approx(float(good), rel=1e-6)
  g = jax.grad(lambda x: pose_bins_rel_loss(_P(x), {"object_extrinsics": E})["pose_bins_rel"])(
    jnp.zeros_like(t)
  )
  assert np.isfinite(np.asarray(g)).all() and float(jnp.abs(g[0, 1:]).sum()) > 0
  assert float(jnp.abs(g[0, 0]).sum()) == 0.0
  with pytest.raises(ValueError, match="camera_view_bins_relative"):
    pose_bins_rel_loss(_P(None), {"object_extrinsics": E})
  with pytest.raises(ValueError, match="object_extrinsics"):
    pose_bins_rel_loss(_P(t), {})


def test_model_reads_its_cameras_from_the_joint_bins():
  from artsplat_jax.geometry import quat_to_rotmat, xyzw_to_wxyz
  from artsplat_jax.model import ModelConfig, apply, init
  from artsplat_jax.model.artsplat import group_of

  with pytest.raises(ValueError, match="camera_view_bins_relative"):
    ModelConfig.tiny(camera_view_bins_relative=True)  # needs bins
  cfg = ModelConfig.tiny(
    img_size=56,
    patch_size=8,
    patch_embed="conv_stem",
    camera_object_frame=True,
    camera_view_bins=(12, 4),
    camera_view_bins_readout="tokens",
    camera_view_bins_relative=True,
    use_gaussian_head=False,
    use_joint_head=False,
  )
  graphdef, params = init(cfg, seed=0)
  assert params["view_rel_head"]["out"]["weight"].shape == (256, 12)
  assert group_of("view_rel_head/out/weight", cfg) == "camera"
  imgs = jnp.asarray(np.random.default_rng(0).uniform(size=(2, 2, 56, 56, 3)).astype(np.float32))
  p = apply(graphdef, params, imgs)
  assert p.view_logits_rel.shape == (2, 2, 12)
  joint = vb.combine_relative_bins(
    p.view_logits_az.reshape(4, 12), p.view_logits_rel.reshape(4, 12)
  )
  R_obj = vb.bins_to_rotation(joint, p.view_logits_el.reshape(4, 4)).reshape(2, 2, 3, 3)
  R_last = quat_to_rotmat(xyzw_to_wxyz(p.pose_enc_object_list[-1, ..., 3:7]))
  np.testing.assert_allclose(np.asarray(R_last), np.asarray(R_obj), atol=1e-5)
  # camera_view_bins_relative_read=False: the same head and logits, cameras from the bins alone
  alone_cfg = dataclasses.replace(cfg, camera_view_bins_relative_read=False)
  graphdef_alone, params_alone = init(alone_cfg, seed=0)
  q = apply(graphdef_alone, params, imgs)
  np.testing.assert_array_equal(np.asarray(q.view_logits_rel), np.asarray(p.view_logits_rel))
  R_alone = vb.bins_to_rotation(
    q.view_logits_az.reshape(4, 12), q.view_logits_el.reshape(4, 4)
  ).reshape(2, 2, 3, 3)
  R_q = quat_to_rotmat(xyzw_to_wxyz(q.pose_enc_object_list[-1, ..., 3:7]))
  np.testing.assert_allclose(np.asarray(R_q), np.asarray(R_alone), atol=1e-5)
  assert not np.allclose(np.asarray(R_q), np.asarray(R_last), atol=1e-3)  # the reading differs
  # off by default: no head, no logits
  plain = ModelConfig.tiny(camera_object_frame=True, camera_view_bins=(12, 4))
  assert "view_rel_head" not in init(plain, seed=0)[1]
