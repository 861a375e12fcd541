"""Joining the fragments of a part that discovery left seen in a single state.

A model whose joint map is noisy per view (the tiny model: each view's axis is off by tens of
degrees in its own direction) makes HDBSCAN cut one part into one cluster per input view, so
each fragment holds one state's Gaussians and shows no motion (or a few views' worth of two
states). Three steps, each involving at least one fragment (a part seen in fewer states than
the other); two parts seen in several states each were told apart by their motion and stay so:

  1. one type, overlapping in space in every state both are seen in: one surface seen from
     several views. They join when `fragment_overlap` of either one's Gaussians of that state
     lie within `fragment_eps` of the other's (normalized units, as observed: no joint values
     are needed, so the noisy ones cannot keep them apart);
  2. across states: fragments of disjoint state sets and one joint type are paired, best joint
     agreement first (cost = sign-free axis angle / `pair_angle_deg` + revolute axis-line
     distance / `pair_pivot`; pairs beyond either bound are not paired), each fragment at most
     once per state it lacks;
  3. what is still seen in one state and holds less than `fragment_min_fraction` of all moving
     Gaussians joins the static base (a remnant whose motion is unknown).

Parts then are refitted and renumbered by type and support as `discover_parts` orders them.
"""

from __future__ import annotations

import numpy as np

from artsplat_jax.geometry.joints import JointType
from artsplat_jax.infer.parts.confidence import make_part
from artsplat_jax.infer.parts.datatypes import Part, PartConfig
from artsplat_jax.infer.parts.fitting import line_offset

__all__ = ["join_fragments"]

_OVERLAP_SAMPLES = 1500  # points per fragment in the overlap test (deterministic subsample)


def _overlap(a: np.ndarray, b: np.ndarray, eps: float, rng: np.random.Generator) -> float:
  """Share of a's points [Na, 3] (subsampled) within eps of some point of b [Nb, 3]."""
  from scipy.spatial import cKDTree

  if len(a) > _OVERLAP_SAMPLES:
    a = a[rng.choice(len(a), _OVERLAP_SAMPLES, replace=False)]
  d = cKDTree(b).query(a, k=1, distance_upper_bound=eps)[0]
  return float(np.isfinite(d).mean())


def _overlap_in(gi, gj, s, state, positions, cfg, rng) -> bool:
  """Do groups gi, gj overlap in state s (`fragment_overlap` of either one's Gaussians of that
  state within `fragment_eps` of the other's)?"""
  pi = positions[gi["mem"][state[gi["mem"]] == s]]
  pj = positions[gj["mem"][state[gj["mem"]] == s]]
  eps = cfg.fragment_eps
  return max(_overlap(pi, pj, eps, rng), _overlap(pj, pi, eps, rng)) >= cfg.fragment_overlap


def _pair_cost(a: Part, b: Part, cfg: PartConfig) -> float:
  """Joint disagreement of two parts of one type (inf beyond the pairing bounds)."""
  ang = float(np.degrees(np.arccos(np.clip(abs(float(np.dot(a.axis, b.axis))), 0.0, 1.0))))
  if ang > cfg.pair_angle_deg:
    return np.inf
  cost = ang / max(cfg.pair_angle_deg, 1e-9)
  if a.joint_type == JointType.REVOLUTE:
    dist = line_offset(a.axis, a.pivot, b.pivot)
    if dist > cfg.pair_pivot:
      return np.inf
    cost += dist / max(cfg.pair_pivot, 1e-9)
  return cost


def join_fragments(
  labels, parts, joint_map, weights, state, positions, num_states, config: PartConfig
):
  """Join the one-state fragments of parts (module docstring) and refit what was joined.

  Args:
    labels [M] int (0 base, k = parts[k-1]); parts: list[Part]; joint_map [M, 11];
    weights [M] > 0; state [M] birth states; positions [M, 3] Gaussian centres (canonical
    normalized frame); num_states S; config: PartConfig (fragment_* / pair_*).
  Returns:
    (labels [M], parts) renumbered 1..P', ordered by joint type then support; unchanged
    input when there is no fragment to join or drop.
  """
  labels = np.asarray(labels)
  if num_states < 2:  # one state: every part is "seen in one state", nothing is a fragment
    return labels, parts
  rng = np.random.default_rng(config.seed)
  groups = [
    dict(
      mem=np.flatnonzero(labels == p.index),
      t=p.joint_type,
      part=p,
      probs=[(p.diagnostics.get("cluster_probability", 1.0), p.support)],
    )
    for p in parts
  ]
  for g in groups:
    g["states"] = frozenset(np.unique(state[g["mem"]]).tolist())
  changed = False

  def join(i, j):  # group j into group i (j's slot becomes None)
    gi, gj = groups[i], groups[j]
    gi["mem"] = np.concatenate([gi["mem"], gj["mem"]])
    gi["states"] = gi["states"] | gj["states"]
    gi["probs"] += gj["probs"]
    gi["part"] = None  # refit below
    groups[j] = None

  # 1. one type, overlapping in space in every state both are seen in (at least one of the
  # two a fragment: two parts seen in several states each were kept apart by their motion)
  for i in range(len(groups)):
    for j in range(i + 1, len(groups)):
      gi, gj = groups[i], groups[j]
      if gi is None or gj is None or gi["t"] != gj["t"]:
        continue
      common = sorted(gi["states"] & gj["states"])
      if not common or (len(gi["states"]) > 1 and len(gj["states"]) > 1):
        continue
      if all(_overlap_in(gi, gj, s, state, positions, config, rng) for s in common):
        join(i, j)
        changed = True
  groups = [g for g in groups if g is not None]
  _refit(groups, joint_map, weights, state, num_states, config)

  # 2. across states, best joint agreement first
  pairs = []
  for i, gi in enumerate(groups):
    for j in range(i + 1, len(groups)):
      gj = groups[j]
      if gi["t"] != gj["t"] or gi["states"] & gj["states"]:
        continue
      if len(gi["states"]) > 1 and len(gj["states"]) > 1:
        continue  # only fragments are paired
      c = _pair_cost(gi["part"], gj["part"], config)
      if np.isfinite(c):
        pairs.append((c, i, j))
  alive = list(range(len(groups)))  # group index -> the group it was joined into
  for _, i, j in sorted(pairs):
    ri, rj = _root(alive, i), _root(alive, j)
    if ri == rj or groups[ri]["states"] & groups[rj]["states"]:
      continue
    join(ri, rj)
    alive[rj] = ri
    changed = True
  groups = [g for g in groups if g is not None]

  # 3. small one-state remnants join the base
  moving = sum(g["mem"].size for g in groups)
  keep = [
    g
    for g in groups
    if len(g["states"]) > 1 or g["mem"].size >= config.fragment_min_fraction * moving
  ]
  changed |= len(keep) != len(groups)
  if not changed:
    return labels, parts
  keep.sort(key=lambda g: (g["t"], -g["mem"].size))
  new_labels = np.zeros_like(labels)
  new_parts = []
  m = labels.shape[0]
  for k, g in enumerate(keep, start=1):
    sup = np.array([n for _, n in g["probs"]], np.float64)
    prob = float(np.sum(sup * [p for p, _ in g["probs"]]) / sup.sum())
    p = make_part(k, g["t"], g["mem"], prob, joint_map, weights, state, num_states, m, config)
    if len(g["probs"]) > 1:
      p.diagnostics["joined_fragments"] = len(g["probs"])
    new_labels[g["mem"]] = k
    new_parts.append(p)
  return new_labels.astype(labels.dtype), new_parts


def _root(alive, i):
  while alive[i] != i:
    i = alive[i]
  return i


def _refit(groups, joint_map, weights, state, num_states, config):
  """Fit the joint of every group whose part was invalidated by a join (for step 2's pairing
  costs; the index is a placeholder, the final parts are made afresh)."""
  m = state.shape[0]
  for g in groups:
    if g["part"] is None:
      g["part"] = make_part(
        0, g["t"], g["mem"], 1.0, joint_map, weights, state, num_states, m, config
      )
