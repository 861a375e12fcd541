"""Move a Reconstruction to a target articulation state (paper Eq. 4 via geometry.articulate).

A target is either
  * a float t: every part's value interpolates its observed per-state values piecewise-linearly
    in the state index (t = 0 state A, t = 1 state B, t = k state k for S > 2; values outside
    [0, S-1] extrapolate the first/last segment), or
  * absolute values per part: a dict {part index: theta (rad) | d (normalized units)} or a
    sequence with one value per part (parts[i] -> target[i]); parts missing from a dict stay at
    their state-0 value.
A Gaussian born in state s of part p is moved by Delta = target_p - values_p[s] (DESIGN decision 4).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from artsplat_jax import geometry
from artsplat_jax.geometry.gaussians import Gaussians
from artsplat_jax.infer.reconstruction import Reconstruction

__all__ = ["part_targets", "articulate_to", "delta_table", "filled_values"]


def filled_values(recon: Reconstruction) -> np.ndarray:
  """[P, S] per-state part values with unobserved (NaN) states filled by the nearest observed
  one (no motion is assumed where nothing was seen)."""
  s = recon.num_states
  out = np.zeros((len(recon.parts), s))
  for i, p in enumerate(recon.parts):
    v = np.asarray(p.values, np.float64)
    ok = np.flatnonzero(np.isfinite(v))
    if ok.size == 0:
      continue
    out[i] = np.interp(np.arange(s), ok, v[ok])
  return out


def part_targets(recon: Reconstruction, target) -> np.ndarray:
  """Absolute target value [P] per part (theta rad / d normalized units) for a target spec."""
  vals = filled_values(recon)
  n_parts, s = vals.shape
  if isinstance(target, Mapping):
    out = vals[:, 0].copy() if n_parts else np.zeros(0)
    for key, v in target.items():
      k = int(key)
      if not 1 <= k <= n_parts:
        raise ValueError(
          f"articulate_to: target names part {k}, but the reconstruction has parts 1..{n_parts}"
        )
      out[k - 1] = float(v)
    return out
  if isinstance(target, (Sequence, np.ndarray)) and not isinstance(target, str):
    arr = np.asarray(target, np.float64).reshape(-1)
    if arr.size != n_parts:
      raise ValueError(f"articulate_to: got {arr.size} target values for {n_parts} parts")
    return arr
  try:
    t = float(target)
  except (TypeError, ValueError):
    raise ValueError(
      f"articulate_to: target must be a float t, a dict or a sequence, got {type(target).__name__}"
    ) from None
  if not np.isfinite(t):
    raise ValueError(f"articulate_to: t must be finite, got {t}")
  if s == 1 or n_parts == 0:
    return vals[:, 0] if n_parts else np.zeros(0)
  seg = int(np.clip(np.floor(t), 0, s - 2))
  frac = t - seg
  return vals[:, seg] + frac * (vals[:, seg + 1] - vals[:, seg])


def delta_table(recon: Reconstruction, target) -> np.ndarray:
  """[P+1, S] motion Delta for a Gaussian of part p (row 0 = base, zeros) born in state s."""
  tgt = part_targets(recon, target)
  vals = filled_values(recon)
  table = np.zeros((len(recon.parts) + 1, recon.num_states))
  table[1:] = tgt[:, None] - vals
  return table


@jax.jit
def _move(means, quats, part, state, types, axes, pivots, deltas):
  return geometry.articulate(
    means, quats, types[part], axes[part], pivots[part], deltas[part, state]
  )


def articulate_to(recon: Reconstruction, target) -> Gaussians:
  """Gaussians of `recon` at the target state.

  Returns:
    `geometry.Gaussians` [M] (means [M,3], quats [M,4] wxyz, scales [M,3], opacities [M],
    sh [M,K,3]) as numpy, canonical normalized frame; scales/opacities/sh are unchanged (SH is
    not rotated, as in AnySplat). `part` is unset (so a PLY written from it has no labels);
    `.replace(part=recon.part)` adds the labels.
  """
  p = len(recon.parts)
  types = np.zeros(p + 1, np.int32)
  axes = np.zeros((p + 1, 3), np.float32)
  pivots = np.zeros((p + 1, 3), np.float32)
  for i, part in enumerate(recon.parts):
    types[i + 1], axes[i + 1], pivots[i + 1] = part.joint_type, part.axis, part.pivot
  deltas = delta_table(recon, target).astype(np.float32)
  if recon.num_gaussians == 0:
    means, quats = recon.means, recon.quats
  else:
    means, quats = _move(
      jnp.asarray(recon.means),
      jnp.asarray(recon.quats),
      jnp.asarray(recon.part),
      jnp.asarray(recon.state),
      jnp.asarray(types),
      jnp.asarray(axes),
      jnp.asarray(pivots),
      jnp.asarray(deltas),
    )
  return recon.gaussians.replace(means=np.asarray(means), quats=np.asarray(quats), part=None)
