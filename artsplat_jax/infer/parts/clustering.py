"""Clustering of one joint type's Gaussians: features, HDBSCAN on a subsample, nearest-centroid
assignment of the rest.

Revolute Gaussians are clustered on Plücker line coordinates (a, a x p) and prismatic Gaussians
on the axis direction a alone (paper Sec. 3.3); HDBSCAN infers the number of clusters. HDBSCAN's
cost grows super-linearly, so it sees a fixed-size random subsample and every Gaussian then goes
to the nearest cluster centroid in the same feature space (O(N K)).
"""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.cluster import HDBSCAN

from artsplat_jax.geometry.joints import JM_AXIS, JM_PIVOT, JointType
from artsplat_jax.infer.parts.datatypes import PartConfig

__all__ = ["joint_features", "cluster", "assign"]


def joint_features(joint_map: np.ndarray, joint_type: int) -> np.ndarray:
  """Clustering features: Plücker (a, a x p) [.., 6] for revolute, axis a [.., 3] for prismatic.

  Args:
    joint_map: [.., 11] joint-map channels (canonical normalized frame).
    joint_type: 1 or 2.
  """
  a = joint_map[..., JM_AXIS]
  if joint_type == JointType.REVOLUTE:
    return np.concatenate([a, np.cross(a, joint_map[..., JM_PIVOT])], -1)
  if joint_type == JointType.PRISMATIC:
    return a
  raise ValueError(f"joint_features: joint_type must be 1 or 2, got {joint_type}")


def cluster(feats: np.ndarray, cfg: PartConfig, rng: np.random.Generator):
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


def assign(feats: np.ndarray, cents: np.ndarray, radius: float):
  """Nearest centroid (chunked to bound memory); -1 where farther than `radius`."""
  out = np.empty(feats.shape[0], np.int64)
  for s in range(0, feats.shape[0], 262144):
    f = feats[s : s + 262144]
    d2 = ((f[:, None, :] - cents[None]) ** 2).sum(-1)
    k = d2.argmin(1)
    k[d2[np.arange(k.size), k] > radius**2] = -1
    out[s : s + 262144] = k
  return out
