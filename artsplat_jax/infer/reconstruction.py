"""Post-processing shared by the model path and the oracle: per-pixel Gaussians -> Reconstruction.

Steps (host side, numpy): filter pixels (finite, opacity, optional depth-confidence quantile) ->
voxel merge per birth state (`merge.voxel_merge`) -> activation (model raw channels) or
renormalisation (already activated parameters) -> part discovery (`parts.discover_parts`) ->
everything moved into the frame of the predicted camera 0 (`frame.to_first_camera`).

All geometry is in the canonical normalized frame (camera of image 0; lengths / r̄): image 0's
extrinsics in a Reconstruction are exactly [I | 0].
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

import numpy as np

from artsplat_jax.geometry.gaussians import Gaussians, as_gaussians
from artsplat_jax.geometry.joints import JM_CHANNELS
from artsplat_jax.infer.merge import voxel_merge
from artsplat_jax.infer.parts import PartConfig, discover_parts

__all__ = ["PostConfig", "Reconstruction", "postprocess"]

SH_C0 = 0.28209479177387814  # DC basis constant of real SH (colour = C0 * sh0 + 0.5)


@dataclasses.dataclass(frozen=True)
class PostConfig:
  """Post-processing knobs.

  voxel_size: merge voxel edge (normalized units; DESIGN decision 5: 0.003). None = no merge.
  min_opacity: drop per-pixel Gaussians with opacity below this before merging.
  conf_quantile: drop pixels whose depth confidence is below this quantile (0 = keep all).
  parts: PartConfig for HDBSCAN part discovery.
  """

  voxel_size: float | None = 0.003
  min_opacity: float = 0.005
  conf_quantile: float = 0.0
  parts: PartConfig = PartConfig()


@dataclasses.dataclass
class Reconstruction:
  """An articulated Gaussian reconstruction (numpy, canonical normalized frame).

  Gaussians (M of them): means [M,3], quats [M,4] wxyz (unit), scales [M,3] (std devs,
  normalized units), opacities [M] in [0,1], sh [M,K,3] (K = 1, 4, 9, 16 or 25; colour =
  SH sum + 0.5), state [M] int32 birth state, part [M] int32 (0 = static base, k = parts[k-1]).
  parts: list[Part]. extrinsics [S,V,3,4] w2c and intrinsics [S,V,3,3] (pixels) of the input
  images, image size (height, width). message: e.g. "no moving part found ...".
  timings: seconds per post-processing step.
  `gaussians`: the Gaussian fields and their part labels as one `geometry.Gaussians` [M]
  (`replace_gaussians` is the inverse).
  """

  means: np.ndarray
  quats: np.ndarray
  scales: np.ndarray
  opacities: np.ndarray
  sh: np.ndarray
  state: np.ndarray
  part: np.ndarray
  parts: list
  extrinsics: np.ndarray
  intrinsics: np.ndarray
  height: int
  width: int
  message: str | None = None
  timings: dict = dataclasses.field(default_factory=dict)

  @property
  def num_states(self) -> int:
    return int(self.extrinsics.shape[0])

  @property
  def num_gaussians(self) -> int:
    return int(self.means.shape[0])

  @property
  def gaussians(self) -> Gaussians:
    """Gaussians [M] of the reconstruction (the arrays themselves, not copies), with
    part = `self.part`."""
    return Gaussians(
      means=self.means,
      quats=self.quats,
      scales=self.scales,
      opacities=self.opacities,
      sh=self.sh,
      part=self.part,
    )

  def replace_gaussians(self, g: Gaussians) -> "Reconstruction":
    """A copy whose Gaussian fields (and `part`, when g has one) are g's; the rest is shared."""
    extra = {} if g.part is None else dict(part=g.part)
    return dataclasses.replace(
      self,
      means=g.means,
      quats=g.quats,
      scales=g.scales,
      opacities=g.opacities,
      sh=g.sh,
      **extra,
    )


def _get(preds: Any, name: str):
  """Field `name` of `preds`, a `model.Predictions` or a dict of its fields (the oracle's)."""
  if isinstance(preds, dict):
    return preds.get(name)
  return getattr(preds, name, None)


def _normalize_quats(q: np.ndarray) -> np.ndarray:
  n = np.linalg.norm(q, axis=-1, keepdims=True)
  out = np.where(n > 1e-12, q / np.maximum(n, 1e-12), np.array([1.0, 0, 0, 0], q.dtype))
  return out.astype(np.float32)


def postprocess(
  preds: Any,
  config: PostConfig = PostConfig(),
  raw_to_gaussians: Callable[[np.ndarray], dict] | None = None,
) -> Reconstruction:
  """Turn per-pixel predictions into a Reconstruction.

  Args:
    preds: `model.Predictions` or a dict with the same fields, leading [S, V, H, W]:
      `gaussians` (a `geometry.Gaussians`, or a dict of its fields: means [..,3], quats [..,4]
      wxyz, scales [..,3], opacities [..], sh [..,K,3]), `merge_conf` [S,V,H,W], `joint_map` [S,V,H,W,11],
      `extrinsics` [S,V,3,4], `intrinsics` [S,V,3,3]; optional `depth_conf` [S,V,H,W],
      `gaussians_raw` [S,V,H,W,83] and `valid` [S,V,H,W] bool (oracle: GT foreground).
    config: PostConfig.
    raw_to_gaussians: if given (and `gaussians_raw` present), the raw channels are merged as
      AnySplat does (pre-activation averaging) and this maps merged raw [M,83] to a dict of
      activated means-free parameters (quats, scales, opacities, sh). Otherwise the activated
      parameters are merged directly (quaternions sign-aligned to w >= 0 first).
  Returns:
    Reconstruction.
  """
  t0 = time.perf_counter()
  g = _get(preds, "gaussians")
  if g is None:
    raise ValueError("postprocess: preds has no `gaussians`")
  g = as_gaussians(g)
  means = np.asarray(g.means, np.float32)
  if means.ndim != 5 or means.shape[-1] != 3:
    raise ValueError(f"postprocess: gaussians.means must be [S,V,H,W,3], got {means.shape}")
  s_, v_, h_, w_ = means.shape[:4]
  n = s_ * v_ * h_ * w_
  jm = np.asarray(_get(preds, "joint_map"), np.float32)
  if jm.shape != (s_, v_, h_, w_, JM_CHANNELS):
    raise ValueError(
      f"postprocess: joint_map must be {(s_, v_, h_, w_, JM_CHANNELS)}, got {jm.shape}"
    )
  conf = _get(preds, "merge_conf")
  conf = np.zeros(n, np.float32) if conf is None else np.asarray(conf, np.float32).reshape(n)
  opac = np.asarray(g.opacities, np.float32).reshape(n)
  state = np.repeat(np.arange(s_, dtype=np.int32), v_ * h_ * w_)

  keep = np.isfinite(means.reshape(n, 3)).all(-1) & (opac >= config.min_opacity)
  valid = _get(preds, "valid")
  if valid is not None:
    keep &= np.asarray(valid, bool).reshape(n)
  dconf = _get(preds, "depth_conf")
  if dconf is not None and config.conf_quantile > 0:
    dc = np.asarray(dconf, np.float32).reshape(n)
    keep &= dc >= np.quantile(dc[keep], config.conf_quantile) if keep.any() else keep

  raw = _get(preds, "gaussians_raw")
  use_raw = raw_to_gaussians is not None and raw is not None
  if use_raw:
    feats = np.asarray(raw, np.float32).reshape(n, -1)
  else:
    quats = np.asarray(g.quats, np.float32).reshape(n, 4)
    quats = np.where(quats[:, :1] < 0, -quats, quats)
    sh = np.asarray(g.sh, np.float32)
    k = sh.shape[-2]
    feats = np.concatenate(
      [
        quats,
        np.asarray(g.scales, np.float32).reshape(n, 3),
        opac[:, None],
        sh.reshape(n, k * 3),
      ],
      -1,
    )
  jm_flat = jm.reshape(n, JM_CHANNELS)
  t1 = time.perf_counter()
  if config.voxel_size is None:
    m_pts, m_state = means.reshape(n, 3)[keep], state[keep]
    gfeat, m_jm = feats[keep], jm_flat[keep]
  else:
    res = voxel_merge(
      means.reshape(n, 3), [feats, jm_flat], conf, config.voxel_size, group=state, valid=keep
    )
    m_pts, m_state = res.points, res.group
    gfeat, m_jm = res.features
  t2 = time.perf_counter()
  if use_raw:
    act = raw_to_gaussians(gfeat)
    quats = _normalize_quats(np.asarray(act["quats"], np.float32))
    scales = np.asarray(act["scales"], np.float32)
    opacities = np.asarray(act["opacities"], np.float32)
    sh = np.asarray(act["sh"], np.float32)
  else:
    quats = _normalize_quats(gfeat[:, 0:4])
    scales = gfeat[:, 4:7]
    opacities = gfeat[:, 7]
    sh = gfeat[:, 8:].reshape(-1, k, 3)
  t3 = time.perf_counter()
  seg = discover_parts(m_jm, m_state, s_, weights=opacities, config=config.parts, positions=m_pts)
  t4 = time.perf_counter()
  recon = Reconstruction(
    means=m_pts.astype(np.float32),
    quats=quats,
    scales=scales,
    opacities=opacities,
    sh=sh,
    state=m_state.astype(np.int32),
    part=seg.labels,
    parts=seg.parts,
    extrinsics=np.asarray(_get(preds, "extrinsics"), np.float32),
    intrinsics=np.asarray(_get(preds, "intrinsics"), np.float32),
    height=h_,
    width=w_,
    message=seg.message,
    timings=dict(filter=t1 - t0, merge=t2 - t1, activate=t3 - t2, parts=t4 - t3),
  )
  # The camera head predicts camera 0 freely (near, not at, the identity): move everything into
  # its frame so image 0's world-to-camera is exactly [I | 0], as the outputs promise.
  from artsplat_jax.infer.frame import to_first_camera

  recon = to_first_camera(recon)
  t5 = time.perf_counter()
  recon.timings.update(frame=t5 - t4, total=t5 - t0)
  return recon
