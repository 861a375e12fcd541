"""A discovered part's confidence, warning and diagnostics, from its fitted joint.

confidence = support_term * axis_term * pivot_term * motion_term, each in [0, 1]:
  support_term  HDBSCAN's mean membership probability of the part's cluster(s);
  axis_term     exp(-axis_spread / AXIS_SPREAD_SCALE_DEG);
  pivot_term    exp(-pivot_spread / PIVOT_SPREAD_SCALE) (revolute; 1 for prismatic);
  motion_term   min(1, observed motion / the config's small-motion threshold).
"""

from __future__ import annotations

import numpy as np

from artsplat_jax.geometry.joints import JointType, joint_info
from artsplat_jax.infer.parts.datatypes import Part, PartConfig
from artsplat_jax.infer.parts.fitting import fit_joint

__all__ = ["AXIS_SPREAD_SCALE_DEG", "PIVOT_SPREAD_SCALE", "make_part"]

# Spreads at which the axis and pivot terms fall to 1/e. They are of the order of the tolerances
# under which two clusters already count as one joint (PartConfig.merge_angle_deg = 5 deg,
# merge_distance = 0.05 normalized units): a part whose own Gaussians disagree by 10 deg about
# the axis (twice the merge angle), or by 0.05 about the axis line, is as uncertain as two
# joints that would be merged, and scores about 0.37 on that term.
AXIS_SPREAD_SCALE_DEG = 10.0
PIVOT_SPREAD_SCALE = 0.05


def make_part(index, t, mem, prob, joint_map, w, state, num_states, m, cfg: PartConfig) -> Part:
  """The Part of member Gaussians `mem` (indices into joint_map [M, 11], w [M], state [M]).

  index: its part id; t: joint type 1 | 2; prob: its cluster's mean membership probability;
  m: M (for the support fraction).
  """
  fit = fit_joint(joint_map[mem], w[mem], state[mem], t, num_states)
  seen = fit.values[np.isfinite(fit.values)]
  motion = float(seen.max() - seen.min()) if seen.size >= 2 else 0.0
  if t == JointType.REVOLUTE:
    small = cfg.small_rotation_deg
    motion_obs = float(np.degrees(motion))
    unit = "deg"
  else:
    small = cfg.small_translation
    motion_obs = motion
    unit = "normalized units"
  motion_term = float(min(1.0, motion_obs / small))
  axis_term = float(np.exp(-fit.axis_spread / AXIS_SPREAD_SCALE_DEG))
  pivot_term = (
    float(np.exp(-fit.pivot_spread / PIVOT_SPREAD_SCALE)) if t == JointType.REVOLUTE else 1.0
  )
  support_term = float(np.clip(prob, 0.0, 1.0))
  confidence = support_term * axis_term * pivot_term * motion_term
  warning = None
  if seen.size < 2:
    warning = (
      f"part {index} ({joint_info(t).name}) was observed in fewer than 2 states: its "
      "motion between states is unknown"
    )
  elif motion_obs < small:
    warning = (
      f"part {index} ({joint_info(t).name}) moved only {motion_obs:.3g} {unit} between "
      f"the observed states (< {small:g}): the axis is poorly constrained by the "
      "observations; distrust this joint"
    )
  diagnostics = dict(
    support_fraction=float(mem.size / max(m, 1)),
    cluster_probability=support_term,
    axis_spread_deg=fit.axis_spread,
    pivot_spread=fit.pivot_spread,
    observed_motion=motion_obs,
    observed_motion_unit=unit,
    support_term=support_term,
    axis_term=axis_term,
    pivot_term=pivot_term,
    motion_term=motion_term,
  )
  return Part(
    index=index,
    joint_type=t,
    axis=fit.axis,
    pivot=fit.pivot,
    values=fit.values,
    support=int(mem.size),
    confidence=confidence,
    diagnostics=diagnostics,
    warning=warning,
  )
