"""The two-tap align-corners resize against its dense-matrix twin (values and gradients)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artsplat_jax.model.conv import (
  resize_bilinear_align_corners,
  resize_bilinear_align_corners_reference,
)


@pytest.mark.parametrize(
  "shape,size",
  [
    ((2, 5, 7, 3), (9, 13)),
    ((1, 8, 8, 4), (16, 16)),
    ((2, 9, 4, 2), (4, 9)),
    ((1, 1, 6, 2), (3, 1)),
    ((1, 6, 6, 2), (6, 11)),
  ],
)
def test_resize_matches_dense_twin(shape, size):
  rng = np.random.default_rng(sum(shape) + sum(size))
  x = jnp.asarray(rng.normal(size=shape).astype(np.float32))
  w = jnp.asarray(rng.normal(size=(shape[0],) + size + (shape[3],)).astype(np.float32))
  fast = jax.jit(lambda x: resize_bilinear_align_corners(x, size))
  ref = lambda x: resize_bilinear_align_corners_reference(x, size)  # noqa: E731
  np.testing.assert_allclose(np.asarray(fast(x)), np.asarray(ref(x)), rtol=1e-6, atol=1e-6)
  g = jax.jit(jax.grad(lambda x: jnp.sum(resize_bilinear_align_corners(x, size) * w)))(x)
  gr = jax.grad(lambda x: jnp.sum(ref(x) * w))(x)
  np.testing.assert_allclose(np.asarray(g), np.asarray(gr), rtol=1e-5, atol=1e-5)


def test_resize_bf16_and_vmap():
  rng = np.random.default_rng(0)
  x = jnp.asarray(rng.normal(size=(3, 2, 4, 5, 2)).astype(np.float32))
  out = jax.vmap(lambda a: resize_bilinear_align_corners(a, (7, 9)))(x)
  ref = jnp.stack([resize_bilinear_align_corners_reference(a, (7, 9)) for a in x])
  np.testing.assert_allclose(np.asarray(out), np.asarray(ref), rtol=1e-6, atol=1e-6)
  xb = x[0].astype(jnp.bfloat16)
  ob = resize_bilinear_align_corners(xb, (7, 9))
  assert ob.dtype == jnp.bfloat16
  np.testing.assert_allclose(
    np.asarray(ob, np.float32),
    np.asarray(resize_bilinear_align_corners_reference(xb, (7, 9)), np.float32),
    atol=3e-2,
  )
