"""Observed motion of a Reconstruction's parts, as every export treats it: which parts did not
move between the input states (`unobserved_motion`), the note the exports print about them
(`motion_note`), and each part's estimated joint range (`joint_limits`, the URDF limits and the
sweep's range for such parts)."""

from __future__ import annotations

import numpy as np

from artsplat_jax.infer.articulate_recon import filled_values
from artsplat_jax.infer.reconstruction import Reconstruction

__all__ = ["unobserved_motion", "motion_note", "joint_limits"]


def unobserved_motion(recon: Reconstruction, tol: float = 1e-6) -> list:
  """Indices of the parts whose value is the same at every input state as far as observed
  (a part seen in one state only, or not moving): the input states show no motion for them,
  so their per-state PLYs coincide and a sweep between the states would not move them."""
  vals = filled_values(recon)
  return [p.index for p, v in zip(recon.parts, vals) if float(np.ptp(v)) <= tol]


def motion_note(recon: Reconstruction) -> str | None:
  """What the exports do about parts without observed motion (None if every part moved)."""
  still = unobserved_motion(recon)
  if not still:
    return None
  sweep = (
    "the sweep moves {} over the estimated range instead, from closed to the observed "
    "value (the URDF limits)"
  )
  if len(still) == len(recon.parts):
    return (
      "no part moved between the input states as observed (each was seen in one input "
      "state only, or kept its value): gaussians_state*.ply are therefore identical, and "
      + sweep.format("each part")
    )
  many = len(still) > 1
  return (
    f"part{'s' if many else ''} {', '.join(map(str, still))}: no motion between the input "
    "states observed (seen in one input state only, or kept the same value): "
    + sweep.format("them" if many else "it")
  )


def joint_limits(part) -> tuple[float, float]:
  """(lo, hi) of a part's joint: [min(0, observed), max(observed)], at least 1e-3 wide."""
  v = np.asarray(part.values, np.float64)
  v = v[np.isfinite(v)]
  lo = min(0.0, float(v.min()) if v.size else 0.0)
  hi = max(float(v.max()) if v.size else 0.0, lo + 1e-3)
  return lo, hi
