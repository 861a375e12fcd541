"""Metric formulas against hand-computed values; Hungarian matching with count mismatches."""

import numpy as np
import pytest

from artsplat_jax.eval.matching import UNMATCHED_ANG, UNMATCHED_POS, JointSpec, match_parts
from artsplat_jax.eval.metrics import axis_angle_deg, axis_position, chamfer, psnr, ssim


def test_chamfer_is_squared_and_summed():
  p = np.array([[0.0, 0, 0]])
  g = np.array([[1.0, 0, 0], [3.0, 0, 0]])
  # pred->gt: 1^2 = 1 ; gt->pred: (1 + 9) / 2 = 5 ; sum = 6
  assert chamfer(p, g) == pytest.approx(6.0)
  assert chamfer(g, g) == 0.0
  assert np.isnan(chamfer(np.zeros((0, 3)), g))


def test_axis_angle_sign_invariant_and_position():
  assert axis_angle_deg([0, 0, 1], [0, 0, -1]) == pytest.approx(0.0, abs=1e-4)
  assert axis_angle_deg([1, 0, 0], [1, 1, 0]) == pytest.approx(45.0, abs=1e-4)
  # skew lines: x-axis and the line through (0, 0, 2) along y -> distance 2
  assert axis_position([0, 0, 0], [1, 0, 0], [0, 0, 2], [0, 1, 0]) == pytest.approx(2.0)
  # parallel lines 0.5 apart
  assert axis_position([0, 0, 0], [0, 0, 1], [0.5, 0, 7], [0, 0, -1]) == pytest.approx(0.5)


def test_psnr_ssim():
  a = np.full((8, 16, 16, 3), 0.5, np.float32)
  b = a + 0.1
  np.testing.assert_allclose(psnr(b[0], a[0]), 20.0, atol=1e-3)  # -10 log10(0.01)
  assert psnr(a, b).shape == (8,)
  assert ssim(a[0], a[0]) == pytest.approx(1.0, abs=1e-6)
  rng = np.random.default_rng(0)
  assert ssim(rng.uniform(size=(32, 32, 3)), a[0, :16, :16].repeat(2, 0).repeat(2, 1)) < 0.5
  with pytest.raises(ValueError, match="equal-shape"):
    psnr(a[0], a[0, :8])


def _j(t, axis, pivot=(0, 0, 0)):
  return JointSpec(t, np.asarray(axis, float), np.asarray(pivot, float))


def test_hungarian_matching_with_missing_and_extra_parts():
  gts = [_j(1, [0, 1, 0], [1, 0, 0]), _j(1, [0, 1, 0], [-1, 0, 0]), _j(2, [0, 0, 1])]
  preds = [
    _j(1, [0, 1, 0], [-1.01, 0, 0]),
    _j(2, [0.01, 0, 1]),
    _j(1, [0, 1, 0], [1, 0, 0.02]),
    _j(2, [1, 0, 0]),
  ]
  m = match_parts(preds, gts)
  assert sorted(m.pairs) == [(0, 1), (1, 2), (2, 0)]
  assert m.unmatched_pred == [3] and m.unmatched_gt == []
  assert m.ang.max() < 1.0 and m.pos.max() < 0.03 and m.pos[2] == 0.0
  # One predicted part only: the other GT revolute part is a failure with the penalties.
  m = match_parts(preds[:1], gts)
  assert m.pairs == [(0, 1)] and m.unmatched_gt == [0, 2]
  assert m.ang[0] == UNMATCHED_ANG and m.pos[0] == UNMATCHED_POS and m.pos[2] == 0.0
  # A type mismatch is never matched.
  m = match_parts([_j(2, [0, 1, 0])], gts[:1])
  assert m.pairs == [] and m.unmatched_gt == [0]


def test_state_values_break_ties_between_parts_on_one_axis():
  """Two drawers sliding along the same axis differ only by their per-state displacements."""

  def d(vals):
    return JointSpec(2, np.array([0.0, 0, 1]), np.zeros(3), np.asarray(vals, float))

  gts = [d([0.1, 0.3]), d([0.2, 0.05])]
  m = match_parts([d([0.2, 0.06]), d([0.1, np.nan])], gts)
  assert sorted(m.pairs) == [(0, 1), (1, 0)]
