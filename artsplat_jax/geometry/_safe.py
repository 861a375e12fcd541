"""Numerically safe primitives shared by the geometry modules.

Every function here has a finite value *and* a finite gradient at the degenerate input (zero
vectors, zero under a square root). The pattern is the "double where": the unsafe branch is fed
a harmless dummy value, so its (discarded) gradient cannot be NaN.
"""

import jax.numpy as jnp

# Squared norms below this are treated as zero. fp32 unit-scale geometry never gets close.
EPS2 = 1e-24


def safe_sqrt(x):
  """sqrt(max(x, 0)) with gradient 0 (not inf) at x <= 0. Shape: any."""
  pos = x > EPS2
  return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def safe_norm(v, axis=-1, keepdims=False):
  """Euclidean norm over `axis`; 0 with zero gradient for the zero vector. v: [..., D]."""
  return safe_sqrt(jnp.sum(v * v, axis=axis, keepdims=keepdims))


def safe_normalize(v, axis=-1):
  """v / |v| for non-zero v, the zero vector (gradient 0) for v = 0. v: [..., D] -> [..., D]."""
  n2 = jnp.sum(v * v, axis=axis, keepdims=True)
  ok = n2 > EPS2
  n = jnp.sqrt(jnp.where(ok, n2, 1.0))
  return jnp.where(ok, v / n, 0.0)


def is_nonzero(v, axis=-1):
  """True where the vector v [..., D] has a non-negligible norm. -> [...] bool."""
  return jnp.sum(v * v, axis=axis) > EPS2
