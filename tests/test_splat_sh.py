"""Spherical-harmonics basis of the rasterizer: orthonormality, agreement with scipy, colour."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import sph_harm_y

from artsplat_jax.splat.sh import sh_basis, sh_degree_from_coeffs, sh_to_color


def _sphere_quadrature(n_theta=64, n_phi=128):
  """Gauss-Legendre in cos(theta) x uniform phi: exact for polynomials of degree <= 8 here."""
  u, wu = np.polynomial.legendre.leggauss(n_theta)
  phi = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
  cz, ph = np.meshgrid(u, phi, indexing="ij")
  sz = np.sqrt(1 - cz**2)
  dirs = np.stack([sz * np.cos(ph), sz * np.sin(ph), cz], -1).reshape(-1, 3)
  w = np.repeat(wu, n_phi) * (2 * np.pi / n_phi)
  return dirs, w, np.arccos(cz).reshape(-1), ph.reshape(-1)


@pytest.mark.parametrize("degree", [0, 1, 2, 3, 4])
def test_basis_is_orthonormal_on_the_sphere(degree):
  dirs, w, _, _ = _sphere_quadrature()
  b = np.asarray(sh_basis(jnp.asarray(dirs), degree), np.float64)  # [M, K]
  gram = (b * w[:, None]).T @ b
  assert gram.shape == ((degree + 1) ** 2,) * 2
  np.testing.assert_allclose(gram, np.eye(gram.shape[0]), atol=2e-5)


def test_basis_matches_scipy_real_harmonics_up_to_a_fixed_sign():
  """Each 3DGS basis function is +-1 times the textbook real SH Y_lm (m = index - l)."""
  dirs, _, theta, phi = _sphere_quadrature(16, 32)
  b = np.asarray(sh_basis(jnp.asarray(dirs), 4), np.float64)
  k = 0
  for l in range(5):
    for m in range(-l, l + 1):
      y = sph_harm_y(l, abs(m), theta, phi)
      if m > 0:
        ref = np.sqrt(2) * y.real
      elif m < 0:
        ref = np.sqrt(2) * y.imag
      else:
        ref = y.real
      sign = np.sign(np.sum(ref * b[:, k]))
      assert sign != 0
      np.testing.assert_allclose(b[:, k], sign * ref, atol=2e-6, err_msg=f"l={l} m={m}")
      k += 1


def test_degree_zero_colour_and_clamp_at_zero_only():
  dirs = jnp.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
  sh = jnp.zeros((2, 1, 3)).at[:, 0, :].set(jnp.array([[1.0, -3.0, 0.0], [4.0, 0.0, -4.0]]))
  rgb = sh_to_color(sh, dirs)
  c0 = 0.28209479177387814
  expect = np.maximum(np.array([[c0, -3 * c0, 0.0], [4 * c0, 0.0, -4 * c0]]) + 0.5, 0.0)
  np.testing.assert_allclose(rgb, expect, rtol=1e-6)
  assert float(rgb.max()) > 1.0  # not clamped above (gsplat / INRIA)
  g = jax.grad(lambda s: jnp.sum(sh_to_color(s, dirs)))(sh)
  # Zero gradient exactly where the clamp is active (channel G of row 0, B of row 1).
  np.testing.assert_array_equal(
    np.asarray(g[:, 0, :]) == 0.0, np.array([[False, True, False], [False, False, True]])
  )


def test_lower_degree_evaluation_ignores_higher_coefficients():
  rng = np.random.default_rng(0)
  dirs = rng.normal(size=(5, 3))
  dirs = jnp.asarray(dirs / np.linalg.norm(dirs, axis=-1, keepdims=True), jnp.float32)
  sh = jnp.asarray(rng.normal(size=(5, 25, 3)), jnp.float32)
  full_low = sh_to_color(sh.at[:, 9:].set(0.0), dirs)
  np.testing.assert_allclose(sh_to_color(sh, dirs, degree=2), full_low, rtol=1e-5, atol=1e-6)


def test_bad_coefficient_counts_raise():
  with pytest.raises(ValueError, match="K=5"):
    sh_degree_from_coeffs(5)
  with pytest.raises(ValueError, match="degree"):
    sh_basis(jnp.zeros((1, 3)), 5)
  with pytest.raises(ValueError, match="sh_degree=3"):
    sh_to_color(jnp.zeros((1, 4, 3)), jnp.zeros((1, 3)), degree=3)
