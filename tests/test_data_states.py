"""Articulation state sampling (App. A stratified jitter, App. C eval pairs)."""

import numpy as np
import pytest

from artsplat_jax.data import states


def test_training_states_stratified_and_decorrelated():
  s = states.training_states(np.random.default_rng(0), 3, 16)
  assert s.shape == (16, 3) and np.all((s >= 0) & (s < 1))
  for j in range(3):  # one value in each of the 16 bins, per joint
    assert sorted((s[:, j] * 16).astype(int)) == list(range(16))
  # each joint has its own permutation of the bins
  bins = (s * 16).astype(int)
  assert not np.array_equal(bins[:, 0], bins[:, 1]) and not np.array_equal(bins[:, 1], bins[:, 2])
  again = states.training_states(np.random.default_rng(0), 3, 16)
  np.testing.assert_array_equal(s, again)
  with pytest.raises(ValueError):
    states.training_states(np.random.default_rng(0), 1, 0)


def test_eval_states_gap():
  s = states.eval_states(np.random.default_rng(1), 6, min_gap=0.3)
  assert s.shape == (2, 6) and np.all((s >= 0) & (s <= 1))
  assert np.all(np.abs(s[0] - s[1]) >= 0.3 - 1e-12)
  many = states.eval_states(np.random.default_rng(2), 200)
  assert 0.3 < np.mean(many[0] < many[1]) < 0.7  # which state is more open is random per joint
  with pytest.raises(ValueError):
    states.eval_states(np.random.default_rng(0), 1, min_gap=1.0)
