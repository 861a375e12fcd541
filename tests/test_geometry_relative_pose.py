"""geometry.pose_encoding_relative_to_first: cameras in a shared frame -> relative to frame 0."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from artsplat_jax import geometry as g


def _random_cameras(seed, n=5):
  rng = np.random.default_rng(seed)
  q = rng.normal(size=(n, 4))
  q /= np.linalg.norm(q, axis=-1, keepdims=True)
  R = np.asarray(g.quat_to_rotmat(jnp.asarray(q, jnp.float32)))
  t = rng.normal(size=(n, 3)).astype(np.float32)
  E = np.concatenate([R, t[..., None]], -1).astype(np.float32)
  K = np.tile(np.array([[60.0, 0, 28], [0, 55.0, 28], [0, 0, 1]], np.float32), (n, 1, 1))
  return E, K


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_matches_extrinsics_composition(seed):
  E, K = _random_cameras(seed)
  enc = g.extri_intri_to_pose_encoding(jnp.asarray(E), jnp.asarray(K), 56, 56)
  rel = np.asarray(g.pose_encoding_relative_to_first(enc))
  E_rel = g.compose_extrinsics(jnp.asarray(E), g.invert_extrinsics(jnp.asarray(E[0]))[None])
  want = np.asarray(g.extri_intri_to_pose_encoding(E_rel, jnp.asarray(K), 56, 56))
  np.testing.assert_allclose(rel, want, atol=2e-5)
  np.testing.assert_allclose(rel[0, :7], [0, 0, 0, 0, 0, 0, 1], atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.1, 5.0))
def test_invariant_to_the_shared_frame_and_quaternion_scale(seed, scale):
  E, K = _random_cameras(seed)
  G, _ = _random_cameras(seed + 1, 1)  # a rigid change of the shared frame: E_i -> E_i G⁻¹
  E2 = np.asarray(g.compose_extrinsics(jnp.asarray(E), g.invert_extrinsics(jnp.asarray(G))))
  a = g.extri_intri_to_pose_encoding(jnp.asarray(E), jnp.asarray(K), 56, 56)
  b = g.extri_intri_to_pose_encoding(jnp.asarray(E2), jnp.asarray(K), 56, 56)
  b = b.at[..., 3:7].multiply(scale)  # the head's quaternions need not be unit
  np.testing.assert_allclose(
    np.asarray(g.pose_encoding_relative_to_first(a)),
    np.asarray(g.pose_encoding_relative_to_first(b)),
    atol=5e-5,
  )


def test_degenerate_inputs_jit_vmap_grad():
  enc = jnp.zeros((2, 4, 9))  # zero quaternions count as the identity
  f = jax.jit(jax.vmap(g.pose_encoding_relative_to_first))
  out = np.asarray(f(enc))
  assert np.isfinite(out).all()
  np.testing.assert_allclose(out[..., 3:7], np.tile([0, 0, 0, 1.0], (2, 4, 1)))
  grad = jax.grad(lambda e: jnp.sum(g.pose_encoding_relative_to_first(e) ** 2))(enc)
  assert np.isfinite(np.asarray(grad)).all()
  # a single frame is its own reference
  one = jnp.asarray([[0.3, -0.2, 1.0, 0.1, 0.2, 0.3, 0.9, 0.8, 0.7]])
  np.testing.assert_allclose(
    np.asarray(g.pose_encoding_relative_to_first(one)), [[0, 0, 0, 0, 0, 0, 1, 0.8, 0.7]], atol=1e-6
  )
