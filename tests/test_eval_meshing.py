"""TSDF fusion and the density mesher recover a known sphere / plane."""

import numpy as np
import pytest

from artsplat_jax.eval.meshing import density_mesh, sample_surface, tsdf_fusion


def _look_at(eye, target=np.zeros(3)):
  f = target - eye
  f /= np.linalg.norm(f)
  up = np.array([0, 0, 1.0]) if abs(f[2]) < 0.9 else np.array([0, 1.0, 0])
  r = np.cross(f, up)
  r /= np.linalg.norm(r)
  d = np.cross(f, r)
  R = np.stack([r, d, f])
  return np.concatenate([R, (-R @ eye)[:, None]], 1)


def _sphere_depth(ext, K, h, w, radius):
  """Ray-cast z-depth of a sphere at the origin (pixel centres at +0.5)."""
  R, t = ext[:, :3], ext[:, 3]
  c = -R.T @ t
  j, i = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
  dirs_cam = np.stack([(j - K[0, 2]) / K[0, 0], (i - K[1, 2]) / K[1, 1], np.ones_like(j)], -1)
  dirs = dirs_cam @ R  # world directions (not unit); z-depth = ray parameter
  a = (dirs**2).sum(-1)
  b = 2 * dirs @ c
  cc = c @ c - radius**2
  disc = b * b - 4 * a * cc
  s = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
  return np.where(disc > 0, s, 0.0)


def test_tsdf_fusion_recovers_sphere():
  h = w = 48
  K = np.array([[60.0, 0, 24], [0, 60, 24], [0, 0, 1]])
  exts = []
  for el in (-40, 0, 40):
    for az in range(0, 360, 60):
      e, a = np.radians(el), np.radians(az)
      exts.append(
        _look_at(2.5 * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)]))
      )
  exts = np.stack(exts)
  depths = np.stack([_sphere_depth(e, K, h, w, 0.5) for e in exts])
  mesh = tsdf_fusion(
    depths,
    exts,
    np.tile(K, (len(exts), 1, 1)),
    bounds=np.array([[-0.7] * 3, [0.7] * 3]),
    resolution=48,
  )
  r = np.linalg.norm(sample_surface(mesh, 2000), axis=-1)
  assert abs(r.mean() - 0.5) < 0.02 and r.std() < 0.02


def test_density_mesh_wraps_points_on_a_plane():
  rng = np.random.default_rng(0)
  pts = np.stack(
    [rng.uniform(-0.5, 0.5, 20000), rng.uniform(-0.5, 0.5, 20000), np.zeros(20000)], -1
  )
  mesh = density_mesh(pts, np.full((20000, 3), 0.005))
  samples = sample_surface(mesh, 3000)
  assert np.abs(samples[:, 2]).max() < 0.05  # a thin shell around z = 0
  assert samples[:, 0].min() < -0.45 and samples[:, 0].max() > 0.45
  assert len(density_mesh(pts[:3]).faces) == 0


def test_tsdf_bad_input():
  with pytest.raises(ValueError, match="depths"):
    tsdf_fusion(
      np.zeros((4, 4)), np.zeros((1, 3, 4)), np.zeros((1, 3, 3)), np.array([[0, 0, 0], [1, 1, 1.0]])
    )
  with pytest.raises(ValueError, match="bounds"):
    tsdf_fusion(
      np.zeros((1, 4, 4)),
      np.zeros((1, 3, 4)),
      np.zeros((1, 3, 3)),
      np.array([[0, 0, 0], [0, 1, 1.0]]),
    )
