"""Validation metrics (train/evaluate.py): an example without pixels of a metric's set is left
out of that metric's mean (not counted as 0), and the loop's validation runs end to end."""

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers.train import smoke_config

from artsplat_jax.geometry.joints import JM_CHANNELS, JM_THETA, JM_TYPE, JointType
from artsplat_jax.train import evaluate, loop, sharding

H = W = 4


def _example(gt_types, pred_types, theta_err_deg=0.0):
  """One example of one 4 x 4 frame: GT / predicted type per pixel ([H, W] ints), a GT joint map
  with axis +z, and a prediction equal to it but for the types and θ (off by theta_err_deg)."""
  gt = np.zeros((1, H, W, JM_CHANNELS), np.float32)
  gt[..., JM_TYPE] = np.eye(3, dtype=np.float32)[np.asarray(gt_types)]
  gt[..., 5] = 1.0  # axis +z (JM_AXIS = 3..5)
  pred = gt.copy()
  pred[..., JM_TYPE] = 10.0 * np.eye(3, dtype=np.float32)[np.asarray(pred_types)]
  pred[..., JM_THETA] += np.radians(theta_err_deg)
  batch = dict(
    joint_map=jnp.asarray(gt),
    mask=jnp.ones((1, H, W), bool),
    depth=jnp.ones((1, H, W)),
  )
  preds = types.SimpleNamespace(joint_map=jnp.asarray(pred), depth=jnp.ones((1, H, W)))
  return preds, batch


def test_example_without_revolute_pixels_is_left_out_of_the_revolute_means():
  R, P = JointType.REVOLUTE, JointType.PRISMATIC
  rev_types = np.full((H, W), R)
  rev_types[:, :2] = P  # half revolute, half prismatic; all predicted prismatic
  a = evaluate.joint_metrics(*_example(rev_types, np.full((H, W), P), theta_err_deg=10.0))
  b = evaluate.joint_metrics(*_example(np.full((H, W), P), np.full((H, W), P)))
  (va, wa), (vb, wb) = a, b
  assert wb["theta_err_deg"] == 0 and wb["pivot_err"] == 0 and wb["d_err"] == 1
  assert wa["theta_err_deg"] == 1 and wa["type_recall_revolute"] == 1
  np.testing.assert_allclose(va["theta_err_deg"], 10.0, rtol=1e-5)
  assert va["type_recall_revolute"] == 0 and va["type_recall_prismatic"] == 1
  # two examples: θ's mean is the revolute example's 10°, not (10 + 0) / 2
  res = [({k: v[k] * w[k] for k in v}, w) for v, w in (a, b)]
  m = evaluate.mean_metrics(res)
  np.testing.assert_allclose(m["theta_err_deg"], 10.0, rtol=1e-5)
  np.testing.assert_allclose(m["type_recall_prismatic"], 1.0)
  assert m["type_recall_revolute"] == 0.0 and m["type_acc"] == pytest.approx(0.75)
  # a metric no example counts for is left out, not reported as 0 or NaN
  assert "theta_err_deg" not in evaluate.mean_metrics([res[1]])
  for v in (*va.values(), *vb.values()):
    assert np.isfinite(v)
  # jit-safe, and an all-static example (no moving pixel) gives zeros with weight 0, no NaN
  preds, batch = _example(np.zeros((H, W), int), np.zeros((H, W), int))
  v, w = jax.jit(
    lambda jm, d: evaluate.joint_metrics(types.SimpleNamespace(joint_map=jm, depth=d), batch)
  )(preds.joint_map, preds.depth)
  assert w["axis_err_deg"] == 0 and w["type_acc"] == 1 and np.isfinite(v["axis_err_deg"])


def test_loop_validation_reports_means_over_the_examples_that_count():
  """loop.evaluate over two val batches of the synthetic stream: every key finite, the loss terms
  and camera errors present, each joint metric a mean over the examples that have its pixels."""
  c = smoke_config(**{"train.eval_batches": 2})
  setup = loop.build(c, sharding.make_mesh(1, 1))
  m = loop.evaluate(setup, c, setup.state)
  assert {"total", "rot_err_deg", "rot_err_identity_deg", "type_acc", "depth_absrel"} <= set(m)
  assert all(np.isfinite(v) for v in m.values())
  assert 0.0 <= m["type_acc"] <= 1.0
