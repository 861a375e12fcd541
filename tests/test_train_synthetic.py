"""The synthetic source yields the store's example layout (docs/INTERFACES.md), built by the
store's own functions, deterministically."""

import numpy as np

from artsplat_jax.data import joint_map as jm
from artsplat_jax.train.synthetic import SyntheticSource


def _layout(S, V, H, W, max_parts):
  K = max_parts + 1
  return dict(
    images=((S, V, H, W, 3), np.float32),
    depth=((S, V, H, W), np.float32),
    mask=((S, V, H, W), np.bool_),
    part=((S, V, H, W), np.int32),
    points=((S, V, H, W, 3), np.float32),
    extrinsics=((S, V, 3, 4), np.float32),
    object_extrinsics=((S, V, 3, 4), np.float32),
    intrinsics=((S, V, 3, 3), np.float32),
    joint_map=((S, V, H, W, 11), np.float32),
    joint_type=((K,), np.int32),
    joint_axis=((K, 3), np.float32),
    joint_pivot=((K, 3), np.float32),
    joint_value=((S, K), np.float32),
    part_valid=((K,), np.bool_),
    rbar=((), np.float32),
    state_s=((S, max_parts), np.float32),
    object_index=((), np.int32),
  )


def test_synthetic_examples_have_the_store_layout():
  S, V, H, W, P = 3, 2, 28, 42, 5
  ex = SyntheticSource(4, S, V, H, W, max_parts=P, seed=3)[2]
  want = _layout(S, V, H, W, P)
  assert set(ex) == set(want)
  for k, (shape, dtype) in want.items():
    assert np.shape(ex[k]) == shape and np.asarray(ex[k]).dtype == dtype, k
  assert int(ex["object_index"]) == 2
  # The GT joint map is the store's function of the joint tables and part labels.
  for s in range(S):
    np.testing.assert_array_equal(
      ex["joint_map"][s],
      jm.joint_map(
        ex["part"][s], ex["joint_type"], ex["joint_axis"], ex["joint_pivot"], ex["joint_value"][s]
      ),
    )
  # Canonical frame: camera 0 is the identity; normalized joint values lie in [0, 1].
  np.testing.assert_allclose(ex["extrinsics"][0, 0], np.eye(3, 4), atol=1e-6)
  assert ((ex["state_s"] >= 0) & (ex["state_s"] <= 1)).all() and ex["state_s"][:, :2].any()
  # GT points are unprojected depth: the camera-0 points have z = depth.
  m = ex["mask"][0, 0]
  np.testing.assert_allclose(ex["points"][0, 0][m][:, 2], ex["depth"][0, 0][m], rtol=1e-5)


def test_synthetic_examples_are_deterministic():
  a, b = SyntheticSource(3, 2, 2, 28, 28, seed=1), SyntheticSource(3, 2, 2, 28, 28, seed=1)
  for k, v in a[1].items():
    np.testing.assert_array_equal(v, b[1][k])
  assert not np.array_equal(a[1]["images"], a[2]["images"])
