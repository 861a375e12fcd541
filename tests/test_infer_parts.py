"""Part discovery on synthetic joint maps: counts, labels, part-level joints, warnings."""

import numpy as np
import pytest

from artsplat_jax.geometry.joints import (
  JM_AXIS,
  JM_CHANNELS,
  JM_D,
  JM_PIVOT,
  JM_THETA,
  JM_TYPE,
  JointType,
)
from artsplat_jax.infer.parts import PartConfig, discover_parts


def _unit(v):
  v = np.asarray(v, float)
  return v / np.linalg.norm(v)


def _joint_rows(n, jtype, axis, pivot, values, rng, axis_noise=0.01, pivot_noise=0.005):
  """n Gaussians per state with noisy per-pixel predictions of one joint."""
  rows, states = [], []
  for s, v in enumerate(values):
    jm = np.zeros((n, JM_CHANNELS))
    jm[:, JM_TYPE.start + jtype] = 5.0  # type logit
    a = axis + axis_noise * rng.normal(size=(n, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    jm[:, JM_AXIS] = a
    if jtype == JointType.REVOLUTE:
      jm[:, JM_PIVOT] = pivot + pivot_noise * rng.normal(size=(n, 3))
      jm[:, JM_THETA] = v + 0.01 * rng.normal(size=n)
    elif jtype == JointType.PRISMATIC:
      jm[:, JM_D] = v + 0.005 * rng.normal(size=n)
    rows.append(jm)
    states.append(np.full(n, s))
  return np.concatenate(rows), np.concatenate(states)


def _line_point(axis, p):
  return p - (p @ axis) * axis


def test_recovers_two_revolute_one_prismatic_and_base():
  rng = np.random.default_rng(1)
  joints = [
    (1, _unit([0, 1, 0]), np.array([0.3, 0.0, 1.0]), [0.2, 1.1], 1500),
    (1, _unit([0, 1, 0]), np.array([-0.3, 0.0, 1.0]), [0.0, 0.7], 900),
    (2, _unit([0, 0, -1]), np.zeros(3), [0.05, 0.25], 600),
  ]
  base_jm, base_st = _joint_rows(3000, 0, np.zeros(3), np.zeros(3), [0, 0], rng)
  jms, sts, truth = [base_jm], [base_st], [np.zeros(len(base_st), int)]
  for k, (t, a, p, vals, n) in enumerate(joints):
    jm, st = _joint_rows(n, t, a, p, vals, rng)
    jms.append(jm), sts.append(st), truth.append(np.full(len(st), k + 1))
  jm, st, truth = map(np.concatenate, (jms, sts, truth))
  perm = rng.permutation(len(st))
  jm, st, truth = jm[perm], st[perm], truth[perm]
  seg = discover_parts(jm, st, num_states=2, config=PartConfig(max_samples=1500))
  assert seg.message is None
  assert len(seg.parts) == 3
  for part in seg.parts:
    members = truth[seg.labels == part.index]
    k = np.bincount(members).argmax()
    assert (members == k).mean() > 0.99
    t, a, p, vals, _ = joints[k - 1]
    assert part.joint_type == t
    assert np.degrees(np.arccos(np.clip(part.axis @ a, -1, 1))) < 1.0
    if t == 1:
      np.testing.assert_allclose(part.pivot, _line_point(a, p), atol=0.01)
    np.testing.assert_allclose(part.values, vals, atol=0.01)
    assert part.warning is None
    assert 0.0 < part.confidence <= 1.0
  assert (seg.labels[truth == 0] == 0).mean() > 0.99


def test_single_revolute_part_and_exact_oracle_inputs():
  """Noise-free (oracle-like) identical rows must still form exactly one part."""
  rng = np.random.default_rng(2)
  jm, st = _joint_rows(
    800,
    1,
    _unit([1, 0, 0]),
    np.array([0, 0.1, 0.9]),
    [0.0, 0.5],
    rng,
    axis_noise=0.0,
    pivot_noise=0.0,
  )
  jm[:, 9] = np.where(st == 0, 0.0, 0.5)
  base, bst = _joint_rows(800, 0, np.zeros(3), np.zeros(3), [0, 0], rng)
  seg = discover_parts(np.concatenate([jm, base]), np.concatenate([st, bst]), 2)
  assert len(seg.parts) == 1
  part = seg.parts[0]
  np.testing.assert_allclose(part.values, [0.0, 0.5], atol=1e-9)
  assert part.diagnostics["axis_spread_deg"] < 1e-3
  assert part.support == 1600


def test_static_object_gives_message_not_crash():
  rng = np.random.default_rng(3)
  jm, st = _joint_rows(500, 0, np.zeros(3), np.zeros(3), [0, 0], rng)
  seg = discover_parts(jm, st, 2)
  assert seg.parts == [] and (seg.labels == 0).all()
  assert "static" in seg.message


def test_small_motion_is_flagged_and_lowers_confidence():
  rng = np.random.default_rng(4)
  jm_small, st = _joint_rows(600, 1, _unit([0, 1, 0]), np.array([0.2, 0, 1]), [0.3, 0.33], rng)
  jm_big, st2 = _joint_rows(600, 1, _unit([0, 1, 0]), np.array([0.2, 0, 1]), [0.3, 1.3], rng)
  small = discover_parts(jm_small, st, 2).parts[0]
  big = discover_parts(jm_big, st2, 2).parts[0]
  assert small.warning is not None and "distrust" in small.warning
  assert big.warning is None
  assert small.confidence < 0.5 * big.confidence


def test_tiny_clusters_are_dissolved_into_base():
  rng = np.random.default_rng(5)
  base, bst = _joint_rows(5000, 0, np.zeros(3), np.zeros(3), [0, 0], rng)
  stray, sst = _joint_rows(3, 1, _unit([0, 0, 1]), np.zeros(3), [0, 1], rng)
  seg = discover_parts(np.concatenate([base, stray]), np.concatenate([bst, sst]), 2)
  assert seg.parts == []


def test_bad_input_raises():
  with pytest.raises(ValueError, match="joint_map"):
    discover_parts(np.zeros((5, 10)), np.zeros(5, int), 2)
  with pytest.raises(ValueError, match="state"):
    discover_parts(np.zeros((5, 11)), np.full(5, 2), 2)


def _rot(axis, ang):
  k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
  return np.eye(3) + np.sin(ang) * k + (1 - np.cos(ang)) * k @ k


@pytest.mark.parametrize("equal_in_a", [False, True])
def test_parts_sharing_one_axis_are_split_by_their_motion(equal_in_a):
  """A column of two touching drawers (same axis) and two stacked doors on one hinge line."""
  rng = np.random.default_rng(6)
  n = 700
  rows, sts, pos, truth = [], [], [], []
  a_pri = np.array([0.0, 0.0, -1.0])
  a_rev = np.array([0.0, 1.0, 0.0])
  hinge = np.array([0.3, 0.0, 2.0])
  d_vals = {1: (0.05, 0.3), 2: (0.05 if equal_in_a else 0.15, 0.1)}
  t_vals = {3: (0.0, 1.2), 4: (0.6, 0.2)}
  for s in range(2):
    for k in (1, 2):  # drawers: fronts at y in [0, .1] and [.1, .2] (touching), x in [-.3, 0]
      u = rng.uniform(size=(n, 2))
      p = (
        np.stack([-0.3 + 0.3 * u[:, 0], 0.1 * (k - 1) + 0.1 * u[:, 1], np.full(n, 2.0)], -1)
        + d_vals[k][s] * a_pri
      )
      jm = np.zeros((n, 11))
      jm[:, 2], jm[:, 3:6], jm[:, 10] = 5, a_pri, d_vals[k][s]
      rows.append(jm), sts.append(np.full(n, s)), pos.append(p), truth.append(np.full(n, k))
    for k in (3, 4):  # doors on one hinge line, y in [-.4,-.2] and [-.2, 0] (touching)
      u = rng.uniform(size=(n, 2))
      p = np.stack([0.3 + 0.3 * u[:, 0], -0.4 + 0.2 * (k - 3) + 0.2 * u[:, 1], np.full(n, 2.0)], -1)
      p = (p - hinge) @ _rot(a_rev, t_vals[k][s]).T + hinge
      jm = np.zeros((n, 11))
      jm[:, 1], jm[:, 3:6], jm[:, 6:9], jm[:, 9] = 5, a_rev, [0.3, 0, 2.0], t_vals[k][s]
      rows.append(jm), sts.append(np.full(n, s)), pos.append(p), truth.append(np.full(n, k))
  jm, st, pos, truth = map(np.concatenate, (rows, sts, pos, truth))
  seg = discover_parts(jm, st, 2, positions=pos)
  assert len(seg.parts) == 4
  for part in seg.parts:
    members = truth[seg.labels == part.index]
    k = np.bincount(members).argmax()
    assert (members == k).mean() > 0.98
    expect = d_vals[k] if k <= 2 else t_vals[k]
    np.testing.assert_allclose(part.values, expect, atol=0.01)
  # Without positions the paper's plain clustering merges each shared axis into one part.
  assert len(discover_parts(jm, st, 2).parts) == 2


def _split_drawer(
  rng, values_a=(0.1224, 0.1224), values_b=(0.1212, 0.1212), offset=1.0, axis_b=(0, 0, -1)
):
  """One prismatic joint whose Gaussians of state A and of state B lie apart (a model's
  geometry that does not overlap once closed), so the motion split cuts it in two."""
  n = 400
  a, sa = _joint_rows(n, 2, _unit([0, 0, -1]), np.zeros(3), values_a, rng)
  b, sb = _joint_rows(n, 2, _unit(axis_b), np.zeros(3), values_b, rng)
  keep_a, keep_b = sa == 0, sb == 1
  base, sbase = _joint_rows(1500, 0, np.zeros(3), np.zeros(3), [0, 0], rng)
  jm = np.concatenate([base, a[keep_a], b[keep_b]])
  st = np.concatenate([sbase, sa[keep_a], sb[keep_b]])
  pos = np.concatenate(
    [
      rng.uniform(-1, 1, (len(sbase), 3)) + [0, 0, 5],
      rng.uniform(0, 0.2, (keep_a.sum(), 3)),
      rng.uniform(0, 0.2, (keep_b.sum(), 3)) + offset,
    ]
  )
  return jm, st, pos


def test_parts_whose_joints_coincide_are_merged():
  rng = np.random.default_rng(7)
  jm, st, pos = _split_drawer(rng)
  off = PartConfig(coincident_angle_deg=-1.0)  # merge disabled: the defect
  seg = discover_parts(jm, st, 2, config=off, positions=pos)
  assert len(seg.parts) == 2
  assert [np.isfinite(p.values).sum() for p in seg.parts] == [1, 1]
  seg = discover_parts(jm, st, 2, positions=pos)
  assert len(seg.parts) == 1
  p = seg.parts[0]
  assert p.diagnostics["merged_from"] == 2 and p.support == 800
  np.testing.assert_allclose(p.values, [0.1224, 0.1212], atol=2e-3)
  assert set(np.unique(seg.labels)) == {0, 1} and (seg.labels == 1).sum() == 800


@pytest.mark.parametrize("case", ["values", "axis"])
def test_parts_with_different_joints_stay_apart(case):
  rng = np.random.default_rng(8)
  if case == "values":  # same axis, values 0.02 apart: two drawers of one column
    jm, st, pos = _split_drawer(rng, values_b=(0.1424, 0.1424))
  else:  # values equal, axes 3 degrees apart
    jm, st, pos = _split_drawer(rng, axis_b=(0, np.sin(np.radians(3)), -np.cos(np.radians(3))))
  assert len(discover_parts(jm, st, 2, positions=pos).parts) == 2


def test_revolute_parts_merge_only_on_the_same_axis_line():
  from artsplat_jax.infer.parts import Part, merge_coincident_parts

  ax = _unit([0, 1, 0])

  def part(i, pivot, values):
    return Part(
      index=i,
      joint_type=1,
      axis=ax,
      pivot=np.asarray(pivot, float),
      values=np.asarray(values, float),
      support=100,
      confidence=0.5,
      diagnostics={"cluster_probability": 0.5},
    )

  rng = np.random.default_rng(9)
  rows = []
  for piv, vals in (([0.3, 0, 1.0], [0.2, 1.1]), ([0.302, 0, 1.0], [0.2, 1.1])):
    jm, st = _joint_rows(100, 1, ax, np.array(piv), vals, rng, axis_noise=0.0, pivot_noise=0.0)
    rows.append((jm, st))
  jm = np.concatenate([r[0] for r in rows])
  st = np.concatenate([r[1] for r in rows])
  labels = np.repeat([1, 2], 200)
  w = np.ones(400)
  near = [part(1, [0.3, 0, 1.0], [0.2, 1.1]), part(2, [0.302, 0, 1.0], [0.2, 1.1])]
  lab, parts = merge_coincident_parts(labels, near, jm, w, st, 2)
  assert len(parts) == 1 and (lab == 1).all()
  np.testing.assert_allclose(parts[0].pivot[0], 0.301, atol=1e-3)
  far = [part(1, [0.3, 0, 1.0], [0.2, 1.1]), part(2, [0.32, 0, 1.0], [0.2, 1.1])]
  lab, parts = merge_coincident_parts(labels, far, jm, w, st, 2)
  assert len(parts) == 2 and (lab == labels).all()
