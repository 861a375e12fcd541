"""The data of part discovery: its knobs (`PartConfig`), one discovered `Part`, the result
(`PartSegmentation`), and the coincidence thresholds they use (joint types:
`geometry.joints`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from artsplat_jax.geometry.joints import joint_info

# Two discovered parts whose joints coincide are one part that clustering or the motion split
# cut in two (seen with the tiny model: one drawer came out as a state-A part and a state-B
# part with the same axis and value). They coincide when the axes are within a degree, the
# revolute axis lines within a few thousandths (normalized units; pivots of different hinges of
# one object are centimetres, i.e. hundredths, apart), and the joint values agree (per state
# where both were seen, else their medians).
COINCIDENT_AXIS_DEG = 1.0
COINCIDENT_PIVOT = 0.005
COINCIDENT_VALUE_RAD = np.radians(1.0)
COINCIDENT_VALUE = 0.005


@dataclasses.dataclass(frozen=True)
class PartConfig:
  """Knobs of part discovery (lengths in normalized units, angles in degrees).

  max_samples: Gaussians per joint type given to HDBSCAN (the rest are assigned).
  min_cluster_fraction / min_cluster_size: HDBSCAN min_cluster_size = max(size, frac * n).
  assign_radius: a Gaussian farther than this (feature-space distance) from every centroid of
    its type joins the static base instead (outlier predictions).
  min_part_fraction / min_part_size: smaller parts are dissolved into the base.
  merge_angle_deg / merge_distance: clusters whose part-level joints agree this well are one
    part (HDBSCAN may split one part into density modes).
  split_gap_rad / split_gap: parts sharing one axis line (stacked doors, a column of drawers)
    are split where, within one state, the sorted joint values jump by more than this.
  split_eps / split_overlap: two such value groups of different states are the same part if
    at least `split_overlap` of one's points lie within `split_eps` of the other's once both
    are moved to the closed configuration.
  small_rotation_deg / small_translation: observed motion below these gets a warning.
  coincident_angle_deg / coincident_pivot / coincident_value_rad / coincident_value: final
    parts whose joints agree this well are merged (`merge_coincident_parts`).
  join_fragments: join the one-state fragments of parts (`fragments.join_fragments`; needs the
    Gaussian centres; off by default, the paper's discovery: benchmarks/RESULTS.md, session 11,
    has what it changes for the tiny model): parts of one type overlapping in space
    (`fragment_overlap` of either one's Gaussians of a state within `fragment_eps`), then fragments of different states paired by
    joint agreement within `pair_angle_deg` / `pair_pivot`; one-state remnants holding less than
    `fragment_min_fraction` of the moving Gaussians join the base.
  seed: subsample seed (deterministic results).
  """

  max_samples: int = 2000
  min_cluster_fraction: float = 0.02
  min_cluster_size: int = 10
  assign_radius: float = 0.35
  min_part_fraction: float = 0.002
  min_part_size: int = 20
  merge_angle_deg: float = 5.0
  merge_distance: float = 0.05
  split_gap_rad: float = 0.05
  split_gap: float = 0.02
  split_eps: float = 0.02
  split_overlap: float = 0.3
  small_rotation_deg: float = 10.0
  small_translation: float = 0.05
  coincident_angle_deg: float = COINCIDENT_AXIS_DEG
  coincident_pivot: float = COINCIDENT_PIVOT
  coincident_value_rad: float = float(COINCIDENT_VALUE_RAD)
  coincident_value: float = COINCIDENT_VALUE
  join_fragments: bool = False
  fragment_eps: float = 0.1
  fragment_overlap: float = 0.2
  pair_angle_deg: float = 90.0
  pair_pivot: float = 1.0
  fragment_min_fraction: float = 0.05
  seed: int = 0


@dataclasses.dataclass
class Part:
  """One discovered movable part (canonical normalized frame of the first input camera).

  index: part id (>= 1; 0 is the static base) as used in `PartSegmentation.labels`.
  joint_type: 1 revolute, 2 prismatic.
  axis [3]: unit axis. pivot [3]: point of the axis line closest to the origin (revolute;
    zeros for prismatic, where no pivot is defined).
  values [S]: theta_bar (rad) or d_bar (normalized units) per observed state; NaN where no
    Gaussian of this part was observed in that state.
  support: number of Gaussians. confidence: in [0, 1] (product of the terms in `diagnostics`).
  warning: human-readable reason to distrust the joint, or None.
  """

  index: int
  joint_type: int
  axis: np.ndarray
  pivot: np.ndarray
  values: np.ndarray
  support: int
  confidence: float
  diagnostics: dict
  warning: str | None = None

  @property
  def type_name(self) -> str:
    return joint_info(self.joint_type).name


@dataclasses.dataclass
class PartSegmentation:
  """labels [M] int32 (0 = static base, k = parts[k-1]); parts; message (e.g. nothing moves)."""

  labels: np.ndarray
  parts: list
  message: str | None = None
