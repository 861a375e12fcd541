"""Splitting one joint cluster into the parts that share its joint line but move differently
(stacked doors, a column of drawers): 1D gaps of the joint values within a state, linked across
states by overlap in the closed configuration."""

from __future__ import annotations

import numpy as np

from artsplat_jax.geometry.joints import JointType, joint_info
from artsplat_jax.infer.parts.fitting import closed_positions, fit_joint

__all__ = ["split_by_motion"]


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


def split_by_motion(mem, jm, st, pos, jtype, num_states, cfg, min_size, rng):
  """Split one joint cluster into parts that share the joint line but move differently.

  mem: indices (into the [M] arrays jm [M, 11], st [M], pos [M, 3]) of the cluster's
  Gaussians -> list of index arrays, one per part.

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
  fit = fit_joint(jm[mem], w, st[mem], jtype, num_states)
  closed = closed_positions(pos[mem], jm[mem], jtype, fit.axis, fit.pivot)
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
