"""Checkpoint save/load round trip and the model path end to end with a tiny random model."""

import numpy as np
import pytest
from helpers.infer import point_like_splats

from artsplat_jax import model as model_lib
from artsplat_jax.infer import predict as P


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
  cfg = model_lib.ModelConfig.tiny(img_size=56)
  graphdef, params = model_lib.init(cfg, 3)
  path = P.save_model(tmp_path_factory.mktemp("ckpt"), cfg, params)
  return cfg, params, path


def test_missing_checkpoint_is_a_clear_error(tmp_path):
  with pytest.raises(P.MissingCheckpointError, match="config.json"):
    P.load_model(tmp_path)


def test_round_trip_and_reconstruct(tiny):
  cfg, params, path = tiny
  m = P.load_model(path)
  assert m.cfg == cfg
  a = model_lib.flat_params(params)
  b = model_lib.flat_params(m.params)
  assert a.keys() == b.keys()
  for k in a:
    np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]))
  rng = np.random.default_rng(0)
  images = rng.uniform(size=(2, 2, 56, 56, 3)).astype(np.float32)
  recon, preds = P.reconstruct_images(m, images)
  assert recon.num_states == 2 and recon.extrinsics.shape == (2, 2, 3, 4)
  assert recon.num_gaussians > 0 and np.isfinite(recon.means).all()
  np.testing.assert_allclose(np.linalg.norm(recon.quats, axis=-1), 1.0, atol=1e-5)
  # Predicted K is moved to the pixel-centre convention.
  np.testing.assert_allclose(
    recon.intrinsics[..., :2, 2], np.asarray(preds.intrinsics)[..., :2, 2] + 0.5, atol=1e-5
  )
  with pytest.raises(ValueError, match="S >= 2"):
    P.predict(m, images[:1])


def test_mismatched_checkpoint_is_rejected(tiny, tmp_path):
  cfg, params, path = tiny
  other = model_lib.ModelConfig.tiny(img_size=56, embed_dim=64)
  (tmp_path / "config.json").write_text(
    (path / "config.json")
    .read_text()
    .replace(f'"embed_dim": {cfg.embed_dim}', f'"embed_dim": {other.embed_dim}')
  )
  (tmp_path / "params.npz").write_bytes((path / "params.npz").read_bytes())
  with pytest.raises(ValueError, match="shape|match"):
    P.load_model(tmp_path)


def test_padded_jitted_activation_matches_the_model_activation():
  from artsplat_jax.model.heads.gaussian import activate_gaussians

  raw = np.random.default_rng(1).normal(size=(1500, 83)).astype(np.float32)
  got = P.raw_activation(4)(raw)
  ref = activate_gaussians(raw, 4)
  for k in ref:
    assert got[k].shape == np.asarray(ref[k]).shape
    np.testing.assert_allclose(got[k], np.asarray(ref[k]), rtol=1e-5, atol=1e-6)


def test_images_must_be_floats_in_unit_range(tiny):
  cfg, _, path = tiny
  m = P.load_model(path)
  rng = np.random.default_rng(0)
  u8 = rng.integers(0, 256, (2, 2, 56, 56, 3), dtype=np.uint8)
  with pytest.raises(ValueError, match="dtype uint8.*divide by 255"):
    P.predict(m, u8)
  with pytest.raises(ValueError, match=r"\[0, 1\].*divide by 255"):
    P.predict(m, u8.astype(np.float32))
  with pytest.raises(ValueError, match=r"\[0, 1\]"):
    P.check_images(rng.uniform(-1, 1, (2, 2, 56, 56, 3)).astype(np.float32), cfg)
  ok = rng.uniform(size=(2, 2, 56, 56, 3)).astype(np.float32)
  assert P.check_images(ok, cfg).dtype == np.float32
  assert P.check_images(list(ok), cfg).shape == ok.shape  # per-state sequence


def test_much_smaller_images_warn(tiny):
  cfg, _, _ = tiny  # img_size 56
  small = np.full((2, 2, 14, 14, 3), 0.5, np.float32)
  with pytest.warns(UserWarning, match="14x14 px, much smaller than the model's 56"):
    P.check_images(small, cfg)
  import warnings

  with warnings.catch_warnings():
    warnings.simplefilter("error")
    P.check_images(np.full((2, 2, 28, 28, 3), 0.5, np.float32), cfg)  # half: no warning


def test_images_at_a_multiple_of_the_model_resolution_are_box_filtered_to_it(tiny):
  # The 56² tiny probes train on the 112² store downsampled by 2 (data.downsample); evaluation
  # and the demo hand them 112² frames, which must reach the model as training saw them.
  _, _, path = tiny
  m = P.load_model(path)
  rng = np.random.default_rng(2)
  big = rng.uniform(size=(2, 2, 112, 112, 3)).astype(np.float32)
  masks = rng.uniform(size=(2, 2, 112, 112)) > 0.2
  small = big.reshape(2, 2, 56, 2, 56, 2, 3).mean(axis=(3, 5))
  small_masks = masks.reshape(2, 2, 56, 2, 56, 2).all(axis=(3, 5))
  got, got_masks, k = P.fit_to_model(big, m.cfg, masks)
  assert k == 2
  np.testing.assert_allclose(got, small, atol=1e-6)
  np.testing.assert_array_equal(got_masks, small_masks)
  a, _ = P.reconstruct_images(m, big, masks=masks)
  b, _ = P.reconstruct_images(m, small, masks=small_masks)
  assert (a.height, a.width) == (56, 56) and a.num_gaussians == b.num_gaussians > 0
  np.testing.assert_allclose(a.means, b.means, rtol=1e-4, atol=1e-5)
  # at the model's size, or at a size that is not a multiple of it: unchanged
  for shape in ((2, 2, 56, 56, 3), (2, 2, 84, 84, 3)):
    x = rng.uniform(size=shape).astype(np.float32)
    same, none, k = P.fit_to_model(x, m.cfg)
    assert k == 1 and same is x and none is None
  with pytest.raises(ValueError, match="masks must be"):
    P.reconstruct_images(m, big, masks=masks[..., :56])


def test_protocol_dilation_keeps_a_downsampled_models_coverage_at_the_finer_grid(tiny):
  # A 56² model's Gaussians are point-like (it trained through 56² renders with EPS2D there);
  # rendered at 112² the dilation must be the model grid's (EPS2D * 2²) for the splats to cover
  # what they covered in training. The evaluation takes it from `grid_eps2d` at the frames' size.
  from artsplat_jax.infer.rendering import grid_eps2d, render_gaussians
  from artsplat_jax.splat import EPS2D

  _, _, path = tiny
  m = P.load_model(path)
  rng = np.random.default_rng(0)
  eps = {}
  for size in (56, 112, 84):  # 84: not a multiple of 56, so not box-filtered
    x = rng.uniform(size=(2, 2, size, size, 3)).astype(np.float32)
    eps[size] = grid_eps2d(P.reconstruct_images(m, x)[0], size, size)
  assert eps == pytest.approx({56: EPS2D, 112: 4 * EPS2D, 84: EPS2D})
  # one point-like Gaussian per 56² pixel centre, 2 units in front of an identity camera
  g, K56 = point_like_splats(56, 60.0)
  E = np.eye(4, dtype=np.float32)[None, :3]
  K112 = np.diag(np.float32([2, 2, 1])) @ K56
  a56 = render_gaussians(g, E, K56[None], 56, 56)["alpha"].mean()
  a112_fine = render_gaussians(g, E, K112[None], 112, 112)["alpha"].mean()
  a112 = render_gaussians(g, E, K112[None], 112, 112, eps2d=eps[112])["alpha"].mean()
  # (112² pixel centres fall between the 56² splats' centres, so a little less than at 56²)
  assert a56 > 0.95 and a112 > 0.9 and a112_fine < 0.6, (a56, a112, a112_fine)
