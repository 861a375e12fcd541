"""The joint-semantics table of artsplat_jax.geometry.joints: every type has a consistent row, the
joint-map channel slices tile the map, the URDF mapping round-trips, and the consumers (the
articulation transform, the GT joint map) follow the table."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artsplat_jax import geometry as g
from artsplat_jax.data import joint_map as jmap
from artsplat_jax.geometry import joints as J


def _channels(sl):
  return list(range(sl.start, sl.stop)) if isinstance(sl, slice) else [sl]


def test_every_type_has_one_consistent_row():
  assert set(J.JOINT_INFO) == set(J.JointType)
  for t, info in J.JOINT_INFO.items():
    assert info.type is t and J.joint_info(int(t)) is info
  names = [i.name for i in J.JOINT_INFO.values()]
  symbols = [i.symbol for i in J.JOINT_INFO.values()]
  assert len(set(names)) == len(names) and len(set(symbols)) == len(symbols)
  # A type moves iff it has a transform, and then it has a value channel and a unit.
  for t, info in J.JOINT_INFO.items():
    moves = info.transform is not None
    assert (t in J.MOVING_TYPES) == moves
    assert (info.value_channel is not None) == moves and bool(info.unit) == moves
    assert (t in J.LENGTH_TYPES) == info.length_value
  assert J.JointType.STATIC not in J.MOVING_TYPES
  # Codes are what the datasets store: never renumbered.
  assert [int(t) for t in J.JointType] == [0, 1, 2]


def test_unknown_codes_are_refused():
  with pytest.raises(ValueError, match="unknown joint type 3"):
    J.joint_info(3)
  assert J.joint_info(np.int32(2)).name == "prismatic"


def test_channel_slices_tile_the_joint_map_in_order():
  parts = [J.JM_TYPE, J.JM_AXIS, J.JM_PIVOT, J.JM_THETA, J.JM_D]
  flat = [c for sl in parts for c in _channels(sl)]
  assert flat == list(range(J.JM_CHANNELS))  # no gap, no overlap, documented order
  # ... and the documented numbers (docs/INTERFACES.md; stored datasets and checkpoints use them)
  assert (J.JM_TYPE, J.JM_AXIS, J.JM_PIVOT, J.JM_THETA, J.JM_D, J.JM_CHANNELS) == (
    slice(0, 3),
    slice(3, 6),
    slice(6, 9),
    9,
    10,
    11,
  )
  # One type channel per joint type, at JM_TYPE.start + code.
  assert J.width(J.JM_TYPE) == len(J.JointType)
  # Invariant channels then variant channels, together the whole map.
  assert _channels(J.JM_INVARIANT) + _channels(J.JM_VARIANT) == list(range(J.JM_CHANNELS))
  assert _channels(J.JM_INVARIANT) == (
    _channels(J.JM_TYPE) + _channels(J.JM_AXIS) + _channels(J.JM_PIVOT)
  )
  # The variant channels are exactly the moving types' value channels, one each.
  values = [J.JOINT_INFO[t].value_channel for t in J.MOVING_TYPES]
  assert sorted(values) == _channels(J.JM_VARIANT) and len(set(values)) == len(values)


def test_urdf_mapping_round_trips():
  for t, info in J.JOINT_INFO.items():
    assert J.from_urdf(info.urdf) is t
  assert set(J.URDF_TYPES.values()) == set(J.JointType)
  assert J.from_urdf("continuous") is J.JointType.REVOLUTE
  with pytest.raises(ValueError, match="floating"):
    J.from_urdf("floating")


def test_gt_joint_map_follows_the_table():
  jt = np.array([0, 1, 2], np.int32)
  axis = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0]], np.float32)
  pivot = np.array([[0, 0, 0], [0.5, 0, 0], [0, 0, 0]], np.float32)
  value = np.array([0.0, 0.7, 0.2], np.float32)
  part = np.array([[-1, 0, 1, 2]])
  m = jmap.joint_map(part, jt, axis, pivot, value)[0]  # [4, 11]
  assert m.shape[-1] == J.JM_CHANNELS and not m[0].any()  # background: all zero
  for k, t in enumerate(J.JointType, start=1):
    onehot = np.zeros(len(J.JointType))
    onehot[t] = 1
    np.testing.assert_array_equal(m[k, J.JM_TYPE], onehot)
    np.testing.assert_array_equal(m[k, J.JM_AXIS], axis[k - 1])
    np.testing.assert_array_equal(m[k, J.JM_PIVOT], pivot[k - 1])
    for u in J.MOVING_TYPES:  # a type's value sits in its channel, the others are 0
      ch = J.JOINT_INFO[u].value_channel
      assert m[k, ch] == (value[k - 1] if u == t else 0.0)


def _articulate_reference(means, quats, jt, axis, pivot, delta):
  """The paper's Eq. 4 spelled out per type (what `articulate` computed before the table)."""
  a = g.safe_normalize(axis)
  rev, pri = jt == 1, jt == 2
  d_rev, d_pri = jnp.where(rev, delta, 0.0), jnp.where(pri, delta, 0.0)
  R = g.rodrigues(a, d_rev)
  rm = jnp.einsum("...ij,...j->...i", R, means - pivot) + pivot
  rq = g.quat_multiply(g.quat_from_axis_angle(a, d_rev), quats)
  pm = means + d_pri[..., None] * a
  out_m = jnp.where(rev[..., None], rm, jnp.where(pri[..., None], pm, means))
  return out_m, jnp.where(rev[..., None], rq, quats)


def test_articulate_uses_each_types_transform():
  rng = np.random.default_rng(0)
  n = 12
  means = jnp.asarray(rng.normal(size=(n, 3)), jnp.float32)
  quats = g.quat_normalize(jnp.asarray(rng.normal(size=(n, 4)), jnp.float32))
  axis = jnp.asarray(rng.normal(size=(n, 3)), jnp.float32)
  pivot = jnp.asarray(rng.normal(size=(n, 3)), jnp.float32)
  delta = jnp.asarray(rng.uniform(-2, 2, n), jnp.float32)
  jt = jnp.asarray(np.arange(n) % len(J.JointType), jnp.int32)
  got = jax.jit(g.articulate)(means, quats, jt, axis, pivot, delta)
  want = jax.jit(_articulate_reference)(means, quats, jt, axis, pivot, delta)
  for a, b in zip(got, want):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  # Per type: static leaves the Gaussian alone, a moving type applies its row's transform.
  a_unit = g.safe_normalize(axis)
  for t, info in J.JOINT_INFO.items():
    sel = np.asarray(jt) == t
    if info.transform is None:
      np.testing.assert_array_equal(np.asarray(got[0])[sel], np.asarray(means)[sel])
      continue
    m, q = info.transform(means, quats, a_unit, pivot, delta)
    np.testing.assert_allclose(np.asarray(got[0])[sel], np.asarray(m)[sel], atol=1e-6)
    np.testing.assert_allclose(np.asarray(got[1])[sel], np.asarray(q)[sel], atol=1e-6)

  # The gradient flows the same way as the spelled-out transform's.
  def loss(fn, d):
    m, q = fn(means, quats, jt, axis, pivot, d)
    return jnp.sum(m**2) + jnp.sum(q * jnp.arange(4.0))

  np.testing.assert_array_equal(
    np.asarray(jax.grad(lambda d: loss(g.articulate, d))(delta)),
    np.asarray(jax.grad(lambda d: loss(_articulate_reference, d))(delta)),
  )
