"""Joining the one-state fragments of parts (`infer.parts.fragments`), on synthetic objects whose
joint maps are biased per view the way the tiny model's are."""

import numpy as np
from helpers.infer import rot

from artsplat_jax.geometry.joints import JM_AXIS, JM_CHANNELS, JM_PIVOT, JM_THETA, JM_TYPE
from artsplat_jax.infer.parts import PartConfig, discover_parts

ON = PartConfig(join_fragments=True)


def _door(rng, x0, values, views=4, n=300, bias_deg=25.0, first_state=0):
  """A door hinged on the vertical line x = x0, z = 0 (axis +y), a 0.4 x 0.6 panel, seen in
  len(values) states (first_state, first_state + 1, ..) by `views` views each; every view's
  joint map carries its own axis bias (`bias_deg` about a random perpendicular direction), so the views' Plücker features differ.
  Returns (joint_map [N, 11], state [N], positions [N, 3])."""
  axis = np.array([0.0, 1.0, 0.0])
  pivot = np.array([x0, 0.0, 0.0])
  jms, sts, pos = [], [], []
  for s, value in enumerate(values):
    r = rot(axis, value)
    for _ in range(views):
      closed = np.stack(
        [x0 + 0.4 * rng.random(n), 0.6 * rng.random(n), np.zeros(n)], -1
      )  # the panel, closed
      pos.append((closed - pivot) @ r.T + pivot)
      perp = np.cross(axis, rng.normal(size=3))
      a = rot(perp, np.radians(bias_deg)) @ axis
      jm = np.zeros((n, JM_CHANNELS))
      jm[:, JM_TYPE.start + 1] = 5.0
      jm[:, JM_AXIS] = a + 0.01 * rng.normal(size=(n, 3))
      jm[:, JM_AXIS] /= np.linalg.norm(jm[:, JM_AXIS], axis=1, keepdims=True)
      jm[:, JM_PIVOT] = pivot + 0.005 * rng.normal(size=(n, 3))
      jm[:, JM_THETA] = value + 0.02 * rng.normal(size=n)
      jms.append(jm)
      sts.append(np.full(n, first_state + s))
  return np.concatenate(jms), np.concatenate(sts), np.concatenate(pos)


def _base(rng, n=3000):
  jm = np.zeros((n, JM_CHANNELS))
  jm[:, JM_TYPE.start] = 5.0
  pos = np.stack([rng.random(n) - 0.5, rng.random(n), np.full(n, -0.5)], -1)
  return jm, np.repeat([0, 1], n // 2), pos


def _object(*parts):
  jm, st, pos = map(np.concatenate, zip(*parts))
  truth = np.concatenate([np.full(len(p[1]), k) for k, p in enumerate(parts)])
  return jm, st, pos, truth


def _states_seen(seg, st):
  return [np.unique(st[seg.labels == p.index]).tolist() for p in seg.parts]


def test_per_view_fragments_of_one_door_become_one_part():
  rng = np.random.default_rng(0)
  jm, st, pos, truth = _object(_base(rng), _door(rng, 0.0, [0.3, 1.2]))
  off = discover_parts(jm, st, 2, positions=pos, config=PartConfig())
  # the failure this step is for: the views' fragments, each seen in one state
  assert len(off.parts) > 2
  assert all(len(s) == 1 for s in _states_seen(off, st))
  seg = discover_parts(jm, st, 2, positions=pos, config=ON)
  assert len(seg.parts) == 1
  (part,) = seg.parts
  assert _states_seen(seg, st) == [[0, 1]]
  np.testing.assert_allclose(part.values, [0.3, 1.2], atol=0.05)
  assert (seg.labels[truth == 1] == 1).mean() > 0.95
  assert (seg.labels[truth == 0] == 0).all()
  assert part.diagnostics["joined_fragments"] > 1
  assert part.warning is None


def test_two_doors_apart_stay_two_parts_each_across_both_states():
  rng = np.random.default_rng(1)
  jm, st, pos, truth = _object(
    _base(rng), _door(rng, -0.9, [0.2, 1.0]), _door(rng, 0.6, [0.9, 0.1])
  )
  seg = discover_parts(jm, st, 2, positions=pos, config=ON)
  assert len(seg.parts) == 2
  for part in seg.parts:
    members = truth[seg.labels == part.index]
    k = np.bincount(members).argmax()
    assert (members == k).mean() > 0.95  # one door, both states
    assert np.unique(st[seg.labels == part.index]).tolist() == [0, 1]
    np.testing.assert_allclose(part.values, [[0.2, 1.0], [0.9, 0.1]][k - 1], atol=0.05)


def test_small_one_state_remnant_joins_the_base_but_a_small_two_state_part_stays():
  rng = np.random.default_rng(2)
  door = _door(rng, 0.0, [0.3, 1.2])
  remnant = _door(rng, -3.0, [0.5], views=1, n=60)  # far away, one state, 60 Gaussians
  small = _door(rng, 3.0, [0.1, 0.9], views=1, n=60, bias_deg=0.0)  # both states
  jm, st, pos, truth = _object(_base(rng), door, remnant, small)
  seg = discover_parts(jm, st, 2, positions=pos, config=ON)
  assert (seg.labels[truth == 2] == 0).all()
  kept = {int(np.bincount(truth[seg.labels == p.index]).argmax()) for p in seg.parts}
  assert kept == {1, 3}
  loose = discover_parts(
    jm, st, 2, positions=pos, config=PartConfig(join_fragments=True, fragment_min_fraction=0.0)
  )
  assert len(loose.parts) == 3


def test_parts_seen_in_both_states_are_left_alone():
  """A clean object (one cluster per part, both states) is the same with or without the step."""
  rng = np.random.default_rng(3)
  parts = [
    _base(rng),
    _door(rng, -0.9, [0.2, 1.0], bias_deg=0.0),
    _door(rng, 0.6, [0.9, 0.1], bias_deg=0.0),
  ]
  jm, st, pos, _ = _object(*parts)
  on = discover_parts(jm, st, 2, positions=pos, config=ON)
  off = discover_parts(jm, st, 2, positions=pos, config=PartConfig())
  np.testing.assert_array_equal(on.labels, off.labels)
  assert [p.support for p in on.parts] == [p.support for p in off.parts]


def test_pairing_bound_keeps_disagreeing_fragments_apart():
  """Fragments of different states whose axes disagree beyond pair_angle_deg are not paired."""
  rng = np.random.default_rng(4)
  jm, st, pos, _ = _object(
    _base(rng),
    _door(rng, 0.0, [0.3], views=1, bias_deg=0.0),
    _door(rng, 0.0, [1.2], views=1, bias_deg=40.0, first_state=1),
  )
  tight = discover_parts(
    jm, st, 2, positions=pos, config=PartConfig(join_fragments=True, pair_angle_deg=5.0)
  )
  assert len(tight.parts) == 2
  assert all(len(s) == 1 for s in _states_seen(tight, st))
  loose = discover_parts(jm, st, 2, positions=pos, config=ON)
  assert len(loose.parts) == 1


def test_post_option_turns_it_on():
  from artsplat_jax.infer.post_options import post_config

  cfg = post_config({"parts.join_fragments": "true", "parts.fragment_eps": "0.05"}).parts
  assert cfg.join_fragments is True and cfg.fragment_eps == 0.05
  assert post_config({}).parts.join_fragments is False


def test_single_state_input_is_left_alone():
  rng = np.random.default_rng(5)
  jm, st, pos, _ = _object(_base(rng), _door(rng, 0.0, [0.3], views=4))
  st = np.zeros_like(st)
  on = discover_parts(jm, st, 1, positions=pos, config=ON)
  off = discover_parts(jm, st, 1, positions=pos)
  np.testing.assert_array_equal(on.labels, off.labels)
