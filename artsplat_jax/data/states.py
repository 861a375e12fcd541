"""Articulation states: normalized joint values s in [0, 1] per joint (App. A, App. C)."""

from __future__ import annotations

import numpy as np


def training_states(rng: np.random.Generator, num_joints: int, num_states: int = 16) -> np.ndarray:
  """Stratified jitter over [0, 1]: num_states bins, one value per bin, each joint with its own
  random permutation of the bins (decorrelated joints). -> [num_states, num_joints] float64."""
  if num_states < 1 or num_joints < 0:
    raise ValueError(
      f"training_states: need num_states >= 1, num_joints >= 0, got {num_states}, {num_joints}"
    )
  out = np.zeros((num_states, num_joints))
  for j in range(num_joints):
    perm = rng.permutation(num_states)
    out[:, j] = (perm + rng.random(num_states)) / num_states
  return out


def eval_states(rng: np.random.Generator, num_joints: int, min_gap: float = 0.3) -> np.ndarray:
  """Two states (A, B) per held-out object: for every joint |s_A - s_B| >= min_gap, the order
  random per joint. -> [2, num_joints] float64 in [0, 1]."""
  if not 0.0 <= min_gap < 1.0:
    raise ValueError(f"eval_states: min_gap must be in [0, 1), got {min_gap}")
  out = np.zeros((2, num_joints))
  for j in range(num_joints):
    a = rng.random() * (1.0 - min_gap)
    b = a + min_gap + rng.random() * (1.0 - min_gap - a)
    out[:, j] = (a, b) if rng.random() < 0.5 else (b, a)
  return out
