"""Voxel merge: matches a brute-force per-voxel softmax, respects groups, rejects bad input."""

import collections

import numpy as np
import pytest

from artsplat_jax.infer.merge import voxel_merge


def _brute_force(points, feats, conf, vs, group):
  cells = collections.defaultdict(list)
  for i, p in enumerate(points):
    key = (int(group[i]),) + tuple(int(np.floor(x / vs + 0.5)) for x in p)
    cells[key].append(i)
  out = {}
  for key, ids in cells.items():
    c = conf[ids]
    e = np.exp(c - c.max())
    w = e / (e.sum() + 1e-6)
    out[key] = (w @ points[ids], w @ feats[ids], len(ids))
  return out


def test_matches_brute_force_softmax():
  rng = np.random.default_rng(0)
  n = 3000
  points = rng.uniform(-0.02, 0.02, size=(n, 3))  # dense: many points share voxels
  feats = rng.normal(size=(n, 5))
  conf = rng.normal(size=n) * 3
  group = rng.integers(0, 2, n)
  res = voxel_merge(points, feats, conf, voxel_size=0.005, group=group)
  ref = _brute_force(points, feats, conf, 0.005, group)
  assert res.points.shape[0] == len(ref)
  assert res.count.sum() == n
  got = {}
  for i in range(res.points.shape[0]):
    members = np.flatnonzero(res.source == i)
    key = (int(group[members[0]]),) + tuple(
      int(np.floor(x / 0.005 + 0.5)) for x in points[members[0]]
    )
    got[key] = (res.points[i], res.features[i], res.count[i])
    assert res.group[i] == group[members[0]]
  assert got.keys() == ref.keys()
  for key, (p, f, c) in ref.items():
    np.testing.assert_allclose(got[key][0], p, atol=1e-6)
    np.testing.assert_allclose(got[key][1], f, atol=1e-5)
    assert got[key][2] == c


def test_high_confidence_point_dominates_and_groups_do_not_mix():
  points = np.array([[0.0, 0, 0], [0.001, 0, 0], [0.0, 0, 0]])
  feats = np.array([[1.0], [2.0], [5.0]])
  conf = np.array([10.0, -10.0, 0.0])
  res = voxel_merge(points, feats, conf, voxel_size=0.01, group=np.array([0, 0, 1]))
  assert res.points.shape == (2, 3)
  np.testing.assert_allclose(res.features[res.group == 0, 0], [1.0], atol=1e-6)
  np.testing.assert_allclose(res.features[res.group == 1, 0], [5.0], atol=1e-5)
  np.testing.assert_array_equal(np.sort(res.count), [1, 2])


def test_invalid_and_nonfinite_points_are_dropped():
  points = np.array([[0.0, 0, 0], [np.nan, 0, 0], [1.0, 1, 1], [2.0, 2, 2]])
  feats = np.ones((4, 2))
  res = voxel_merge(points, feats, np.zeros(4), 0.1, valid=np.array([1, 1, 1, 0], bool))
  assert res.points.shape[0] == 2
  assert res.source[1] == -1 and res.source[3] == -1
  assert res.source[0] >= 0 and res.source[2] >= 0
  empty = voxel_merge(points, feats, np.zeros(4), 0.1, valid=np.zeros(4, bool))
  assert empty.points.shape == (0, 3) and empty.features.shape == (0, 2)


@pytest.mark.parametrize(
  "kwargs, match",
  [
    (dict(points=np.zeros((4, 2))), "points"),
    (dict(features=np.zeros((3, 2))), "features"),
    (dict(conf=np.zeros(5)), "conf"),
    (dict(voxel_size=0.0), "voxel_size"),
    (dict(group=np.array([0, 0, -1, 0])), "group"),
  ],
)
def test_bad_input_raises(kwargs, match):
  args = dict(points=np.zeros((4, 3)), features=np.zeros((4, 2)), conf=np.zeros(4), voxel_size=0.1)
  args.update(kwargs)
  with pytest.raises(ValueError, match=match):
    voxel_merge(**args)
