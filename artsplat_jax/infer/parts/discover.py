"""`discover_parts`: the pipeline of part discovery over all Gaussians of a reconstruction.

Per moving joint type: cluster (`clustering`), fit each cluster's joint and merge clusters that
describe one joint (`fitting`), split clusters whose members move differently (`splitting`),
make the parts with their confidence (`confidence`); finally merge coincident parts
(`coincident`) and join the one-state fragments of parts (`fragments`).
"""

from __future__ import annotations

import numpy as np

from artsplat_jax.geometry.joints import JM_CHANNELS, JM_TYPE, MOVING_TYPES
from artsplat_jax.infer.parts.clustering import assign, cluster, joint_features
from artsplat_jax.infer.parts.coincident import merge_coincident_parts
from artsplat_jax.infer.parts.confidence import make_part
from artsplat_jax.infer.parts.datatypes import (
  Part,
  PartConfig,
  PartSegmentation,
)
from artsplat_jax.infer.parts.fitting import fit_joint, same_joint
from artsplat_jax.infer.parts.fragments import join_fragments
from artsplat_jax.infer.parts.splitting import split_by_motion

__all__ = ["discover_parts"]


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
      line/axis but move by different amounts (stacked doors, drawers in a column) are split,
      and parts seen in one state only are joined with their other pieces
      (`config.join_fragments`).
  Returns:
    PartSegmentation with parts ordered by joint type then support (largest first). If nothing
    moves, `parts` is empty and `message` says so.
  """
  joint_map, state, w, positions = _check_inputs(joint_map, state, num_states, weights, positions)
  m = joint_map.shape[0]
  rng = np.random.default_rng(config.seed)  # one stream: clustering, then splitting, per type
  jtype = joint_map[:, JM_TYPE].argmax(-1)
  labels = np.zeros(m, np.int32)
  parts: list[Part] = []
  min_size = max(config.min_part_size, int(config.min_part_fraction * m))
  for t in MOVING_TYPES:
    idx = np.flatnonzero(jtype == t)
    if idx.size < min_size:
      continue
    groups = []
    for mem, prob in _joint_clusters(idx, t, joint_map, w, state, num_states, config, rng):
      if mem.size < min_size:
        continue
      pieces = (
        [mem]
        if positions is None
        else split_by_motion(mem, joint_map, state, positions, t, num_states, config, min_size, rng)
      )
      groups += [(piece, prob) for piece in pieces if piece.size >= min_size]
    groups.sort(key=lambda g: -g[0].size)
    for mem, prob in groups:
      parts.append(
        make_part(len(parts) + 1, t, mem, prob, joint_map, w, state, num_states, m, config)
      )
      labels[mem] = len(parts)
  labels, parts = merge_coincident_parts(labels, parts, joint_map, w, state, num_states, config)
  if config.join_fragments and positions is not None:
    labels, parts = join_fragments(
      labels, parts, joint_map, w, state, positions, num_states, config
    )
  message = None
  if not parts:
    message = (
      "no moving part found: the reconstruction is static (every Gaussian belongs to the base)"
    )
  return PartSegmentation(labels=labels, parts=parts, message=message)


def _check_inputs(joint_map, state, num_states, weights, positions):
  """Validated float64 / int64 inputs -> (joint_map [M, JM_CHANNELS], state [M], w [M] > 0, positions
  [M, 3] | None); zero weights become 1e-6, so a zero-opacity part still gets defined means."""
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
  return joint_map, state, np.where(w > 0, w, 1e-6), positions


def _joint_clusters(idx, t, joint_map, w, state, num_states, config, rng) -> list:
  """The Gaussians idx of joint type t clustered (`clustering`), each cluster's joint fitted,
  and clusters that describe the same joint (`fitting.same_joint`) merged -> [(member indices,
  support-weighted mean membership probability)], in cluster order."""
  feats = joint_features(joint_map[idx], t)
  cents, probs = cluster(feats, config, rng)
  labels_t = assign(feats, cents, config.assign_radius)
  fitted = []
  for k in range(cents.shape[0]):
    mem = idx[labels_t == k]
    if mem.size == 0:
      continue
    fit = fit_joint(joint_map[mem], w[mem], state[mem], t, num_states)
    ax, pv = fit.axis, fit.pivot
    for g in fitted:
      if same_joint(g["joint"], (ax, pv), t, config):
        g["members"].append(mem)
        g["probs"].append((probs[k], mem.size))
        break
    else:
      fitted.append({"joint": (ax, pv), "members": [mem], "probs": [(probs[k], mem.size)]})
  out = []
  for g in fitted:
    prob = sum(p * n for p, n in g["probs"]) / sum(n for _, n in g["probs"])
    out.append((np.concatenate(g["members"]), prob))
  return out
