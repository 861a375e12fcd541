"""Forward passes of the tiny config: output shapes, S = 3 states (CSA over all other states),
ablation switches, gradients (finite, remat-invariant), bf16 compute, and the input errors."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artsplat_jax.model import ModelConfig, Predictions, apply, init, validate_images

H = W = 28  # 2×2 patches: keeps every eager op tiny; the DPT resizes still run at all stages.


def _images(S, V, h=H, w=W, seed=0):
  return jnp.asarray(np.random.default_rng(seed).random((S, V, h, w, 3), dtype=np.float32))


def _check_shapes(out: Predictions, cfg, S, V, h, w):
  assert out.pose_enc.shape == (S, V, 9)
  assert out.pose_enc_list.shape == (cfg.camera_iterations, S, V, 9)
  assert out.extrinsics.shape == (S, V, 3, 4) and out.intrinsics.shape == (S, V, 3, 3)
  assert out.depth.shape == out.depth_conf.shape == (S, V, h, w)
  assert out.points.shape == (S, V, h, w, 3)
  if cfg.use_gaussian_head:
    assert out.gaussians_raw.shape == (S, V, h, w, 83) and out.merge_conf.shape == (S, V, h, w)
    g = out.gaussians
    assert g.means.shape == (S, V, h, w, 3) and g.quats.shape == (S, V, h, w, 4)
    assert g.scales.shape == (S, V, h, w, 3) and g.opacities.shape == (S, V, h, w)
    assert g.sh.shape == (S, V, h, w, 25, 3)
  if cfg.use_joint_head:
    assert out.joint_map.shape == (S, V, h, w, 11)
  for leaf in jax.tree.leaves(out):
    assert bool(jnp.all(jnp.isfinite(leaf)))


@pytest.fixture(scope="module")
def tiny():
  cfg = ModelConfig.tiny()
  graphdef, params = init(cfg, 0)
  return cfg, graphdef, params


def test_tiny_forward_three_states(tiny):
  """S = 3 states × V = 2 views: every output's shape, activations, and the state signal."""
  cfg, graphdef, params = tiny
  x = np.array(_images(3, 2))
  x[1] = x[0]  # states 0 and 1 see identical images
  out = apply(graphdef, params, jnp.asarray(x))
  _check_shapes(out, cfg, 3, 2, H, W)
  # Activations: depth/conf positive (exp, 1+exp), unit axis channels, unit wxyz quats,
  # points = unprojection of depth with the predicted cameras (camera-frame z = depth).
  assert float(out.depth.min()) > 0 and float(out.depth_conf.min()) > 1
  n = jnp.linalg.norm(out.joint_map[..., 3:6], axis=-1)
  np.testing.assert_allclose(np.asarray(n), 1.0, atol=1e-4)
  np.testing.assert_allclose(
    np.asarray(jnp.linalg.norm(out.gaussians.quats, axis=-1)), 1.0, atol=1e-4
  )
  R, t = out.extrinsics[..., :3, :3], out.extrinsics[..., :3, 3]
  cam = jnp.einsum("svij,svhwj->svhwi", R, out.points) + t[:, :, None, None]
  np.testing.assert_allclose(np.asarray(cam[..., 2]), np.asarray(out.depth), rtol=1e-3, atol=1e-4)
  np.testing.assert_allclose(np.asarray(out.gaussians.means), np.asarray(out.points))
  # View 1 of states 0 and 1: same pixels, same camera/register tokens (index 1); only the state
  # token differs, and it reaches both the geometry and the variant joint channels.
  assert float(jnp.abs(out.depth[0, 1] - out.depth[1, 1]).max()) > 0
  assert float(jnp.abs(out.joint_map[0, 1, ..., 9:] - out.joint_map[1, 1, ..., 9:]).max()) > 0


def test_csa_keys_exclude_own_state():
  """Changing state 0's images leaves z̃_0's CSA keys/values untouched (only other states)."""
  from artsplat_jax.model.csa import CrossStateAttention
  from artsplat_jax.model.layers import NumpyRngs

  csa = CrossStateAttention(16, 4, rngs=NumpyRngs(0))
  rng = np.random.default_rng(0)
  z = jnp.asarray(rng.normal(size=(3, 16)).astype(np.float32))
  f = rng.normal(size=(3, 5, 16)).astype(np.float32)
  a = csa(z, jnp.asarray(f))
  f2 = f.copy()
  f2[0] = rng.normal(size=(5, 16))  # (a constant shift would vanish in LN)
  b = csa(z, jnp.asarray(f2))
  np.testing.assert_allclose(np.asarray(a[0]), np.asarray(b[0]), atol=1e-5)
  assert float(jnp.abs(a[1] - b[1]).max()) > 1e-3 and float(jnp.abs(a[2] - b[2]).max()) > 1e-3


@pytest.mark.slow
@pytest.mark.parametrize(
  "overrides",
  [
    dict(use_csa=False),  # state token kept, FiLM from z^bb
    dict(use_csa=False, use_state_tokens=False),  # no state token, no CSA, no FiLM
    dict(joint_head_mode="single"),  # one 11-channel head, no FiLM
  ],
)
def test_ablations(overrides):
  cfg = ModelConfig.tiny(**overrides)
  graphdef, params = init(cfg, 0)
  out = apply(graphdef, params, _images(2, 1))
  _check_shapes(out, cfg, 2, 1, H, W)
  paths = set(jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(params)[0])
  has = lambda s: any(s in p for p in paths)
  assert has("'csa'") == cfg.use_csa
  assert has("state_token") == cfg.use_state_tokens
  assert has("film_inv") == (cfg.joint_head_mode == "dual")


def test_no_state_tokens_is_vggt_token_layout():
  cfg = ModelConfig.tiny(use_csa=False, use_state_tokens=False)
  assert cfg.num_special_tokens == 5 and ModelConfig.tiny().num_special_tokens == 6


@pytest.mark.parametrize(
  "bad, msg",
  [
    (np.zeros((2, 2, 27, 28, 3), np.float32), "multiples of 14"),
    (np.zeros((1, 2, 28, 28, 3), np.float32), "S >= 2"),
    (np.zeros((2, 2, 28, 28, 4), np.float32), "3 \\(RGB\\) channels"),
    (np.zeros((2, 28, 28, 3), np.float32), "expected \\[S, V, H, W, 3\\]"),
    (
      [np.zeros((2, 28, 28, 3), np.float32), np.zeros((3, 28, 28, 3), np.float32)],
      "unequal views per state",
    ),
    (np.full((2, 1, 28, 28, 3), np.nan, np.float32), "non-finite"),
    (np.zeros((5, 1, 28, 28, 3), np.float32), "max_states"),
  ],
)
def test_bad_input_raises(bad, msg):
  with pytest.raises(ValueError, match=msg):
    validate_images(bad, ModelConfig.tiny())


def test_apply_validates(tiny):
  cfg, graphdef, params = tiny
  with pytest.raises(ValueError, match="multiples of 14"):
    apply(graphdef, params, jnp.zeros((2, 1, 30, 28, 3)))
  # Per-state lists with equal V are accepted and stacked.
  assert validate_images([np.zeros((2, 28, 28, 3))] * 2).shape == (2, 2, 28, 28, 3)


def _loss(graphdef, images):
  def f(params):
    out = apply(graphdef, params, images)
    return (
      jnp.mean(out.depth)
      + jnp.mean(out.joint_map**2)
      + jnp.mean(out.pose_enc**2)
      + jnp.mean(out.gaussians_raw**2)
    )

  return f


@pytest.mark.slow
def test_grads_finite_remat_invariant_bf16():
  """Gradients are finite even for black images; remat changes nothing; bf16 compute runs with
  fp32 params and stays close to fp32."""
  cfg = ModelConfig.tiny()
  graphdef, params = init(cfg, 0)
  imgs = jnp.zeros((2, 1, H, W, 3))
  g = jax.jit(jax.grad(_loss(graphdef, imgs)))(params)
  assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(g))
  gr_def, _ = init(dataclasses.replace(cfg, remat=True), 0)
  gr = jax.jit(jax.grad(_loss(gr_def, imgs)))(params)
  for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(gr)):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
  bf_def, _ = init(dataclasses.replace(cfg, dtype="bfloat16"), 0)
  x = _images(2, 1)
  o32 = jax.jit(lambda p: apply(graphdef, p, x))(params)
  o16 = jax.jit(lambda p: apply(bf_def, p, x))(params)
  assert o16.depth.dtype == jnp.float32
  assert all(l.dtype == jnp.float32 for l in jax.tree.leaves(params))
  rel = float(jnp.abs(o16.depth - o32.depth).max() / jnp.abs(o32.depth).max())
  assert 0 < rel < 0.1
  # Frame-chunked heads (lax.map, checkpointed) give the same outputs and gradients.
  ch_def, _ = init(dataclasses.replace(cfg, head_frames_chunk=1, remat=True), 0)
  och = jax.jit(lambda p: apply(ch_def, p, x))(params)
  for a, b in zip(jax.tree.leaves(o32), jax.tree.leaves(och)):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5)
  gch = jax.jit(jax.grad(_loss(ch_def, imgs)))(params)
  for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(gch)):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)


@pytest.mark.slow
def test_tiny_jitted_forward_8x112():
  """The trainer's path: jax.jit(jax.vmap(apply)) over a batch of objects, 8 × 112² each."""
  cfg = ModelConfig.tiny()
  graphdef, params = init(cfg, 0)
  x = jax.random.uniform(jax.random.key(0), (2, 2, 4, 112, 112, 3))
  f = jax.jit(jax.vmap(lambda p, im: apply(graphdef, p, im), in_axes=(None, 0)))
  out = f(params, x)
  assert out.depth.shape == (2, 2, 4, 112, 112) and out.joint_map.shape == (2, 2, 4, 112, 112, 11)
  assert all(bool(jnp.all(jnp.isfinite(l))) for l in jax.tree.leaves(out))
