"""Part discovery: HDBSCAN per joint type on the merged Gaussians' joint-map predictions.

Host-side post-processing (numpy + scikit-learn). Following the paper (Sec. 3.3), revolute
Gaussians are clustered on Plücker line coordinates (a, a x p) and prismatic Gaussians on the axis
direction a alone; HDBSCAN infers the number of parts. To scale to millions of Gaussians we cluster
a fixed-size random subsample and assign every Gaussian to the nearest cluster centroid in the
same feature space (HDBSCAN's cost grows super-linearly; the centroid assignment is O(N K)).

Joint-map channel layout (`geometry.joints`, docs/INTERFACES.md): 0-2 type logits, 3-5 unit
axis, 6-8 pivot, 9 theta (rad), 10 d (normalized units); theta/d are absolute from the closed
configuration.
Axis signs are used as predicted (the training target fixes a sign per joint, and theta's sign is
tied to it), so a and -a are different features here.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
from sklearn.cluster import HDBSCAN

from artsplat_jax.geometry.joints import (
  JM_AXIS,
  JM_CHANNELS,
  JM_D,
  JM_PIVOT,
  JM_THETA,
  JM_TYPE,
  MOVING_TYPES,
  JointType,
  joint_info,
)

__all__ = [
  "PartConfig",
  "Part",
  "PartSegmentation",
  "discover_parts",
  "joint_features",
  "merge_coincident_parts",
  "COINCIDENT_AXIS_DEG",
  "COINCIDENT_PIVOT",
  "COINCIDENT_VALUE_RAD",
  "COINCIDENT_VALUE",
]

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
  seed: int = 0


@dataclasses.dataclass
class Part:
  """One discovered movable part (canonical normalized frame of the first input camera).

  index: part id (>= 1; 0 is the static base) as used in `PartSegmentation.labels`.
  joint_type: JointType.REVOLUTE (1) or PRISMATIC (2).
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


def joint_features(joint_map: np.ndarray, joint_type: int) -> np.ndarray:
  """Clustering features: Plücker (a, a x p) [.., 6] for revolute, axis a [.., 3] for prismatic.

  Args:
    joint_map: [.., 11] joint-map channels (canonical normalized frame).
    joint_type: JointType.REVOLUTE or PRISMATIC.
  """
  a = joint_map[..., JM_AXIS]
  if joint_type == JointType.REVOLUTE:
    return np.concatenate([a, np.cross(a, joint_map[..., JM_PIVOT])], -1)
  if joint_type == JointType.PRISMATIC:
    return a
  raise ValueError(f"joint_features: joint_type must be 1 or 2, got {joint_type}")


def _unit(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
  return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def _mean_axis(axes: np.ndarray, w: np.ndarray) -> np.ndarray:
  """Weighted mean direction; falls back to the principal direction if the mean cancels."""
  m = (axes * w[:, None]).sum(0)
  if np.linalg.norm(m) > 1e-6 * max(w.sum(), 1e-12):
    return _unit(m)
  scatter = (axes * w[:, None]).T @ axes
  return np.linalg.eigh(scatter)[1][:, -1]


def _cluster(feats: np.ndarray, cfg: PartConfig, rng: np.random.Generator):
  """HDBSCAN on a subsample; returns (centroids [K, D], mean membership probability [K])."""
  n = feats.shape[0]
  take = (
    rng.choice(n, size=min(n, cfg.max_samples), replace=False)
    if n > cfg.max_samples
    else np.arange(n)
  )
  sample = feats[take]
  mcs = max(cfg.min_cluster_size, int(round(cfg.min_cluster_fraction * sample.shape[0])))
  if sample.shape[0] < max(mcs, 2):
    return sample.mean(0, keepdims=True), np.ones(1)
  # allow_single_cluster: an object with one revolute part must give one cluster, not noise.
  hdb = HDBSCAN(min_cluster_size=mcs, allow_single_cluster=True, copy=True)
  with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    hdb.fit(sample)
  labels = hdb.labels_
  ks = sorted(set(labels.tolist()) - {-1})
  if not ks:  # all noise: treat the whole type as one candidate part (size filter decides)
    return sample.mean(0, keepdims=True), np.array([0.0])
  cents = np.stack([sample[labels == k].mean(0) for k in ks])
  probs = np.array([hdb.probabilities_[labels == k].mean() for k in ks])
  return cents, probs


def _assign(feats: np.ndarray, cents: np.ndarray, radius: float):
  """Nearest centroid (chunked to bound memory); -1 where farther than `radius`."""
  out = np.empty(feats.shape[0], np.int64)
  for s in range(0, feats.shape[0], 262144):
    f = feats[s : s + 262144]
    d2 = ((f[:, None, :] - cents[None]) ** 2).sum(-1)
    k = d2.argmin(1)
    k[d2[np.arange(k.size), k] > radius**2] = -1
    out[s : s + 262144] = k
  return out


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
  order = np.argsort(x)
  cw = np.cumsum(w[order])
  return float(x[order][np.searchsorted(cw, 0.5 * cw[-1])])


def _fit_part(jm, w, st, jtype, num_states):
  """Part-level joint from member Gaussians: axis, pivot, values per state, spreads."""
  axes = _unit(jm[:, JM_AXIS])
  axis = _mean_axis(axes, w)
  cosang = np.clip(axes @ axis, -1.0, 1.0)
  axis_spread = float(np.degrees(np.average(np.arccos(cosang), weights=w)))
  if jtype == JointType.REVOLUTE:
    piv = np.average(jm[:, JM_PIVOT], axis=0, weights=w)
    pivot = piv - (piv @ axis) * axis  # closest point of the line to the origin
    off = jm[:, JM_PIVOT] - pivot
    perp = off - (off @ axis)[:, None] * axis
    pivot_spread = float(np.average(np.linalg.norm(perp, axis=-1), weights=w))
  else:
    pivot = np.zeros(3)
    pivot_spread = 0.0
  chan = joint_info(jtype).value_channel
  # theta_bar / d_bar per state: the paper averages; we take the weighted median, which
  # equals the mean for clean parts but ignores the few Gaussians a neighbouring part lends
  # a cluster at its border (merged boundary voxels, assignment noise).
  values = np.full(num_states, np.nan)
  for s in range(num_states):
    sel = st == s
    if sel.any() and w[sel].sum() > 0:
      values[s] = _weighted_median(jm[sel, chan], w[sel])
  return axis, pivot, values, axis_spread, pivot_spread


def _closed_positions(pos, jm, jtype, axis, pivot):
  """Positions moved to the closed configuration (value 0) with the part-level joint."""
  if jtype == JointType.PRISMATIC:
    return pos - jm[:, JM_D, None] * axis
  ang = -jm[:, JM_THETA]
  k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
  r = pos - pivot
  kr, kkr = r @ k.T, r @ (k @ k).T
  return r + np.sin(ang)[:, None] * kr + (1 - np.cos(ang))[:, None] * kkr + pivot


def _value_groups(v, gap, min_size):
  """1D split of values at gaps > gap; groups smaller than min_size join their neighbour."""
  order = np.argsort(v)
  cuts = np.flatnonzero(np.diff(v[order]) > gap) + 1
  bounds = [0, *cuts.tolist(), v.size]
  groups = [order[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
  merged = []
  for g in groups:
    if merged and (g.size < min_size or merged[-1].size < min_size):
      merged[-1] = np.concatenate([merged[-1], g])
    else:
      merged.append(g)
  return merged


def _split_by_motion(mem, jm, st, pos, jtype, num_states, cfg, min_size, rng):
  """Split one joint cluster into parts that share the joint line but move differently.

  Within each state, Gaussians of different parts have different joint values (1D gaps).
  Value groups of different states are linked when they overlap in the closed configuration;
  a linked component with several groups in one state is split around those groups (another
  state may have had equal values for them).
  """
  from scipy.sparse.csgraph import connected_components
  from scipy.spatial import cKDTree

  chan = joint_info(jtype).value_channel
  gap = cfg.split_gap_rad if jtype == JointType.REVOLUTE else cfg.split_gap
  w = np.ones(mem.size)
  axis, pivot, _, _, _ = _fit_part(jm[mem], w, st[mem], jtype, num_states)
  closed = _closed_positions(pos[mem], jm[mem], jtype, axis, pivot)
  nodes = []  # (state, local indices into mem)
  for s in range(num_states):
    loc = np.flatnonzero(st[mem] == s)
    if loc.size:
      nodes += [(s, loc[g]) for g in _value_groups(jm[mem][loc, chan], gap, min_size)]
  if len(nodes) <= 1:
    return [mem]
  trees, samples = [], []
  for _, loc in nodes:
    sub = loc if loc.size <= 2000 else rng.choice(loc, 2000, replace=False)
    trees.append(cKDTree(closed[sub]))
    samples.append(closed[sub])
  n = len(nodes)
  adj = np.zeros((n, n), bool)
  for i in range(n):
    for j in range(n):
      if i != j and nodes[i][0] != nodes[j][0]:
        d = trees[j].query(samples[i], k=1, distance_upper_bound=cfg.split_eps)[0]
        if np.isfinite(d).mean() >= cfg.split_overlap:
          adj[i, j] = adj[j, i] = True
  ncomp, comp = connected_components(adj, directed=False)
  out = []
  for c in range(ncomp):
    ids = np.flatnonzero(comp == c)
    per_state = np.bincount([nodes[i][0] for i in ids], minlength=num_states)
    if per_state.max() <= 1:
      out.append(mem[np.concatenate([nodes[i][1] for i in ids])])
      continue
    # Seeds: the groups of the state that separates this component the most.
    s_best = int(per_state.argmax())
    seeds = [i for i in ids if nodes[i][0] == s_best]
    seed_tree_pts = np.concatenate([samples[i] for i in seeds])
    seed_lab = np.concatenate([np.full(len(samples[i]), k) for k, i in enumerate(seeds)])
    tree = cKDTree(seed_tree_pts)
    allloc = np.concatenate([nodes[i][1] for i in ids])
    lab = np.empty(allloc.size, np.int64)
    # The seed state's own Gaussians keep their value group.
    off = 0
    for i in ids:
      loc = nodes[i][1]
      if nodes[i][0] == s_best:
        lab[off : off + loc.size] = seeds.index(i)
      else:
        lab[off : off + loc.size] = seed_lab[tree.query(closed[loc], k=1)[1]]
      off += loc.size
    out += [mem[allloc[lab == k]] for k in range(len(seeds))]
  return out


def _same_joint(a, b, jtype, cfg) -> bool:
  cos = float(np.clip(a[0] @ b[0], -1, 1))
  if np.degrees(np.arccos(cos)) > cfg.merge_angle_deg:
    return False
  if jtype == JointType.PRISMATIC:
    return True
  d = b[1] - a[1]
  perp = d - (d @ a[0]) * a[0]
  return float(np.linalg.norm(perp)) <= cfg.merge_distance


def discover_parts(
  joint_map: np.ndarray,
  state: np.ndarray,
  num_states: int,
  weights: np.ndarray | None = None,
  config: PartConfig = PartConfig(),
  positions: np.ndarray | None = None,
) -> PartSegmentation:
  """Group Gaussians into a static base and movable parts, and fit one joint per part.

  Args:
    joint_map: [M, 11] per-Gaussian joint-map channels (after voxel merge), canonical frame.
    state: [M] int birth state of each Gaussian (0..num_states-1).
    num_states: S >= 1.
    weights: [M] non-negative averaging weights for part-level means (e.g. opacity); default 1.
    config: PartConfig.
    positions: [M, 3] Gaussian centres (canonical frame). If given, parts that share a joint
      line/axis but move by different amounts (stacked doors, drawers in a column) are split.
  Returns:
    PartSegmentation with parts ordered by joint type then support (largest first). If nothing
    moves, `parts` is empty and `message` says so.
  """
  joint_map = np.asarray(joint_map, np.float64)
  state = np.asarray(state, np.int64)
  if joint_map.ndim != 2 or joint_map.shape[1] != JM_CHANNELS:
    raise ValueError(f"discover_parts: joint_map must be [M, {JM_CHANNELS}], got {joint_map.shape}")
  m = joint_map.shape[0]
  if state.shape != (m,):
    raise ValueError(f"discover_parts: state must be [M={m}], got {state.shape}")
  if m and (state.min() < 0 or state.max() >= num_states):
    raise ValueError(f"discover_parts: state ids must lie in [0, {num_states})")
  w = np.ones(m) if weights is None else np.asarray(weights, np.float64)
  if w.shape != (m,) or (w < 0).any():
    raise ValueError(f"discover_parts: weights must be [M={m}] and >= 0")
  if positions is not None:
    positions = np.asarray(positions, np.float64)
    if positions.shape != (m, 3):
      raise ValueError(f"discover_parts: positions must be [M={m}, 3], got {positions.shape}")
  w = np.where(w > 0, w, 1e-6)  # a zero-opacity part still gets defined means

  rng = np.random.default_rng(config.seed)
  jtype = joint_map[:, JM_TYPE].argmax(-1)
  labels = np.zeros(m, np.int32)
  parts: list[Part] = []
  min_size = max(config.min_part_size, int(config.min_part_fraction * m))
  for t in MOVING_TYPES:
    idx = np.flatnonzero(jtype == t)
    if idx.size < min_size:
      continue
    feats = joint_features(joint_map[idx], t)
    cents, probs = _cluster(feats, config, rng)
    assign = _assign(feats, cents, config.assign_radius)
    # Fit each cluster, then merge clusters that describe the same joint.
    fitted = []
    for k in range(cents.shape[0]):
      mem = idx[assign == k]
      if mem.size == 0:
        continue
      ax, pv, _, _, _ = _fit_part(joint_map[mem], w[mem], state[mem], t, num_states)
      for g in fitted:
        if _same_joint(g["joint"], (ax, pv), t, config):
          g["members"].append(mem)
          g["probs"].append((probs[k], mem.size))
          break
      else:
        fitted.append({"joint": (ax, pv), "members": [mem], "probs": [(probs[k], mem.size)]})
    groups = []
    for g in fitted:
      mem = np.concatenate(g["members"])
      if mem.size < min_size:
        continue
      prob = sum(p * n for p, n in g["probs"]) / sum(n for _, n in g["probs"])
      pieces = (
        [mem]
        if positions is None
        else _split_by_motion(
          mem, joint_map, state, positions, t, num_states, config, min_size, rng
        )
      )
      groups += [(piece, prob) for piece in pieces if piece.size >= min_size]
    groups.sort(key=lambda g: -g[0].size)
    for mem, prob in groups:
      parts.append(
        _make_part(len(parts) + 1, t, mem, prob, joint_map, w, state, num_states, m, config)
      )
      labels[mem] = len(parts)
  labels, parts = merge_coincident_parts(labels, parts, joint_map, w, state, num_states, config)
  message = None
  if not parts:
    message = (
      "no moving part found: the reconstruction is static (every Gaussian belongs to the base)"
    )
  return PartSegmentation(labels=labels, parts=parts, message=message)


def _coincide(a: Part, b: Part, cfg: PartConfig) -> bool:
  """Do two parts describe one joint (type, axis, axis line, values; see COINCIDENT_*)?"""
  if a.joint_type != b.joint_type:
    return False
  cos = float(np.clip(np.dot(a.axis, b.axis), -1.0, 1.0))
  if np.degrees(np.arccos(cos)) > cfg.coincident_angle_deg:
    return False
  if a.joint_type == JointType.REVOLUTE:
    d = np.asarray(b.pivot, np.float64) - np.asarray(a.pivot, np.float64)
    if np.linalg.norm(d - (d @ a.axis) * np.asarray(a.axis)) > cfg.coincident_pivot:
      return False
  tol = cfg.coincident_value_rad if a.joint_type == JointType.REVOLUTE else cfg.coincident_value
  va, vb = np.asarray(a.values, np.float64), np.asarray(b.values, np.float64)
  both = np.isfinite(va) & np.isfinite(vb)
  if both.any():
    return float(np.abs(va[both] - vb[both]).max()) <= tol
  fa, fb = va[np.isfinite(va)], vb[np.isfinite(vb)]
  if not fa.size or not fb.size:
    return False
  return abs(float(np.median(fa)) - float(np.median(fb))) <= tol


def merge_coincident_parts(
  labels, parts, joint_map, weights, state, num_states, config: PartConfig = PartConfig()
):
  """Merge parts whose joints coincide (`_coincide`, thresholds in `config`) and refit them.

  Args:
    labels [M] int (0 base, k = parts[k-1]); parts: list[Part]; joint_map [M, 11];
    weights [M] > 0; state [M]; num_states S; config.
  Returns:
    (labels, parts) renumbered 1..P' in the original order (the merged part takes the place
    of its first member), unchanged if nothing coincides.
  """
  n = len(parts)
  root = list(range(n))

  def find(i):
    while root[i] != i:
      root[i] = root[root[i]]
      i = root[i]
    return i

  for i in range(n):
    for j in range(i + 1, n):
      if _coincide(parts[i], parts[j], config):
        root[find(j)] = find(i)
  groups: dict[int, list[int]] = {}
  for i in range(n):
    groups.setdefault(find(i), []).append(i)
  if len(groups) == n:
    return labels, parts
  labels = np.asarray(labels)
  new_labels = np.zeros_like(labels)
  new_parts = []
  m = labels.shape[0]
  for members in sorted(groups.values(), key=lambda g: g[0]):
    k = len(new_parts) + 1
    mem = np.flatnonzero(np.isin(labels, [parts[i].index for i in members]))
    if len(members) == 1:
      p = dataclasses.replace(parts[members[0]], index=k)
    else:
      sup = np.array([parts[i].support for i in members], np.float64)
      prob = float(
        np.sum(sup * [parts[i].diagnostics["cluster_probability"] for i in members]) / sup.sum()
      )
      p = _make_part(
        k, parts[members[0]].joint_type, mem, prob, joint_map, weights, state, num_states, m, config
      )
      p.diagnostics["merged_from"] = len(members)
    new_labels[mem] = k
    new_parts.append(p)
  return new_labels.astype(labels.dtype), new_parts


def _make_part(index, t, mem, prob, joint_map, w, state, num_states, m, cfg) -> Part:
  axis, pivot, values, axis_spread, pivot_spread = _fit_part(
    joint_map[mem], w[mem], state[mem], t, num_states
  )
  seen = values[np.isfinite(values)]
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
  axis_term = float(np.exp(-axis_spread / 10.0))
  pivot_term = float(np.exp(-pivot_spread / 0.05)) if t == JointType.REVOLUTE else 1.0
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
    axis_spread_deg=axis_spread,
    pivot_spread=pivot_spread,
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
    axis=axis,
    pivot=pivot,
    values=values,
    support=int(mem.size),
    confidence=confidence,
    diagnostics=diagnostics,
    warning=warning,
  )
