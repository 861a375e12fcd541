"""geometry.Gaussians: the one container of a Gaussian set (pytree, reshape / take / concatenate,
dict conversion) and the places that take or return it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artsplat_jax.geometry import GAUSSIAN_FIELDS, Gaussians, as_gaussians


def _gaussians(lead=(2, 3), k=4, part=False, seed=0) -> Gaussians:
  rng = np.random.default_rng(seed)
  f = lambda *s: rng.normal(size=lead + s).astype(np.float32)  # noqa: E731
  return Gaussians(
    means=f(3),
    quats=f(4),
    scales=np.abs(f(3)),
    opacities=rng.uniform(size=lead).astype(np.float32),
    sh=f(k, 3),
    part=rng.integers(0, 3, size=lead).astype(np.int32) if part else None,
  )


def _assert_same(a: Gaussians, b: Gaussians):
  for k in GAUSSIAN_FIELDS + ("part",):
    x, y = getattr(a, k), getattr(b, k)
    assert (x is None) == (y is None), k
    if x is not None:
      np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=k)


def test_model_gaussians_is_the_container():
  from artsplat_jax.model import Gaussians as ModelGaussians

  assert ModelGaussians is Gaussians


def test_pytree_through_jit_and_vmap():
  g = _gaussians(lead=(5, 7), part=True)
  leaves = jax.tree.leaves(g)
  assert len(leaves) == 6
  # part None adds no leaf, so the model's Predictions keep their leaves.
  assert len(jax.tree.leaves(g.replace(part=None))) == 5

  @jax.jit
  def shift(g, d):
    return g.replace(means=g.means + d)

  out = shift(g, jnp.float32(1.0))
  assert isinstance(out, Gaussians)
  np.testing.assert_allclose(np.asarray(out.means), g.means + 1.0)
  np.testing.assert_array_equal(np.asarray(out.part), g.part)

  # vmap over the first leading axis: each call sees one row of Gaussians [7].
  counts = jax.vmap(lambda g: jnp.sum(g.opacities > 0.5) + 0 * g.part.sum())(g)
  np.testing.assert_array_equal(np.asarray(counts), (g.opacities > 0.5).sum(1))
  rows = jax.vmap(lambda g: g.means.shape[0] + jnp.zeros(()))(g)
  np.testing.assert_array_equal(np.asarray(rows), 7)


def test_shape_count_reshape_flatten_round_trip():
  g = _gaussians(lead=(2, 3, 4), k=9, part=True)
  assert g.shape == (2, 3, 4) and g.count == 24
  flat = g.flatten()
  assert flat.shape == (24,)
  assert flat.sh.shape == (24, 9, 3) and flat.means.shape == (24, 3) and flat.part.shape == (24,)
  np.testing.assert_array_equal(flat.sh[5], g.sh[0, 1, 1])  # row-major order of the leading dims
  _assert_same(flat.reshape(2, 3, 4), g)
  _assert_same(flat.reshape((2, 12)).reshape((2, 3, 4)), g)
  # jax fields reshape too and stay jax arrays
  gj = jax.tree.map(jnp.asarray, g)
  assert isinstance(gj.flatten().means, jax.Array)


def test_take_mask_indices_and_slice():
  g = _gaussians(lead=(10,), part=True)
  mask = g.opacities > 0.5
  sub = g.take(mask)
  assert sub.count == int(mask.sum())
  np.testing.assert_array_equal(sub.sh, g.sh[mask])
  np.testing.assert_array_equal(sub.part, g.part[mask])
  idx = np.flatnonzero(mask)
  _assert_same(g.take(idx), sub)
  _assert_same(g.take(slice(2, 5)), Gaussians(**{k: v[2:5] for k, v in g.to_dict().items()}))
  # a mask over several leading dims selects Gaussians, not rows of a field
  g2 = _gaussians(lead=(2, 3))
  m2 = np.array([[True, False, True], [False, False, True]])
  assert g2.take(m2).shape == (3,)
  np.testing.assert_array_equal(g2.take(m2).quats, g2.quats[m2])


def test_concatenate_round_trip_and_part_consistency():
  g = _gaussians(lead=(9,), part=True)
  parts = [g.take(slice(0, 4)), g.take(slice(4, 9))]
  _assert_same(Gaussians.concatenate(parts), g)
  gj = jax.tree.map(jnp.asarray, g)
  both = Gaussians.concatenate([gj, g])
  assert isinstance(both.means, jax.Array) and both.count == 18
  a = _gaussians(lead=(2, 3))
  assert Gaussians.concatenate([a, a], axis=1).shape == (2, 6)
  with pytest.raises(ValueError, match="part"):
    Gaussians.concatenate([g, g.replace(part=None)])
  with pytest.raises(ValueError, match="no items"):
    Gaussians.concatenate([])


def test_from_dict_round_trip_and_missing_field_named():
  g = _gaussians(part=True)
  _assert_same(Gaussians.from_dict(g.to_dict()), g)
  assert "part" not in g.replace(part=None).to_dict()
  assert as_gaussians(g) is g
  _assert_same(as_gaussians(dict(g.to_dict(), extra=1)), g)
  d = g.to_dict()
  del d["scales"]
  with pytest.raises(KeyError, match="'scales'"):
    Gaussians.from_dict(d)
  with pytest.raises(KeyError, match="'opacities'"):
    as_gaussians(dict(g.to_dict(), opacities=None))
  with pytest.raises(TypeError, match="Gaussians"):
    as_gaussians([g.means])


def test_rasterize_equals_positional_render_views():
  from artsplat_jax import splat

  rng = np.random.default_rng(1)
  n = 64
  g = Gaussians(
    means=(rng.normal(size=(n, 3)) * 0.3 + [0, 0, 3]).astype(np.float32),
    quats=rng.normal(size=(n, 4)).astype(np.float32),
    scales=np.full((n, 3), 0.05, np.float32),
    opacities=np.full(n, 0.8, np.float32),
    sh=rng.normal(size=(n, 4, 3)).astype(np.float32) * 0.3,
    part=np.zeros(n, np.int32),  # ignored by the rasterizer
  )
  view = np.tile(np.eye(4, dtype=np.float32), (2, 1, 1))
  view[1, 0, 3] = 0.2
  K = np.tile(np.array([[40, 0, 16], [0, 40, 16], [0, 0, 1]], np.float32), (2, 1, 1))
  a = splat.rasterize(g, view, K, 32, 32, backend="xla")
  b = splat.render_views(*(getattr(g, k) for k in GAUSSIAN_FIELDS), view, K, 32, 32, backend="xla")
  assert float(np.asarray(a.alpha).max()) > 0.1
  np.testing.assert_array_equal(np.asarray(a.color), np.asarray(b.color))
  np.testing.assert_array_equal(np.asarray(a.depth), np.asarray(b.depth))
  c = splat.rasterize(g, view, K, 32, 32, retry=True, backend="xla")
  np.testing.assert_array_equal(np.asarray(c.color), np.asarray(b.color))
  with pytest.raises(TypeError, match="from_dict"):
    splat.rasterize(g.to_dict(), view, K, 32, 32)


def test_reconstruction_gaussians_and_articulate_to_return_the_container():
  from helpers.infer import synthetic_preds

  from artsplat_jax.infer.articulate_recon import articulate_to
  from artsplat_jax.infer.reconstruction import PostConfig, postprocess

  recon = postprocess(synthetic_preds(), PostConfig(voxel_size=None))
  g = recon.gaussians
  assert isinstance(g, Gaussians) and g.shape == (recon.num_gaussians,)
  assert g.means is recon.means and g.part is recon.part
  moved = articulate_to(recon, 1.0)
  assert isinstance(moved, Gaussians) and moved.part is None
  assert moved.sh is recon.sh
  back = recon.replace_gaussians(moved)
  np.testing.assert_array_equal(back.means, moved.means)
  assert back.part is recon.part  # moved has no labels: the reconstruction's stay
  relabeled = recon.replace_gaussians(g.replace(part=np.zeros_like(recon.part)))
  assert (relabeled.part == 0).all() and (recon.part != 0).any()


def test_ply_round_trip_keeps_the_container(tmp_path):
  from artsplat_jax.infer.export.ply import read_ply, write_ply

  g = _gaussians(lead=(20,), k=16, part=True)
  g = g.replace(
    quats=g.quats / np.linalg.norm(g.quats, axis=-1, keepdims=True),
    opacities=np.clip(g.opacities, 0.05, 0.95),
  )
  back = read_ply(write_ply(tmp_path / "g.ply", g))
  assert isinstance(back, Gaussians)
  np.testing.assert_array_equal(back.part, g.part)
  for k in GAUSSIAN_FIELDS:
    np.testing.assert_allclose(getattr(back, k), getattr(g, k), rtol=1e-5, atol=1e-6, err_msg=k)
  # a dict is accepted and gives the same file
  p_dict = write_ply(tmp_path / "d.ply", g.to_dict())
  assert p_dict.read_bytes() == (tmp_path / "g.ply").read_bytes()
  with pytest.raises(KeyError, match="'sh'"):
    write_ply(tmp_path / "bad.ply", {k: v for k, v in g.to_dict().items() if k != "sh"})
