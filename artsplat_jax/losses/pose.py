"""L_pose: VGGT's camera loss on the 9-number pose encoding, over every camera-head iteration.

Follows VGGT's released training code (`training/loss.py`, `camera_loss`) rather than its
paper, which says smooth-L1: the code's comment reports that plain L1 trained more stably.
  per iteration t of T:  L_T = mean |ΔT| (each element clamped to <= 100),
                         L_R = mean |Δq|  (xyzw, GT standardized to w >= 0),
                         L_FL = mean |ΔFoV| (fov_h, fov_w in radians);
  weights 0.6^(T-1-t) (the last iteration gets 1); the weighted sum is divided by T;
  L_pose = w_T L_T + w_R L_R + w_FL L_FL  (VGGT: 1, 1, 0.5).
The loss is zeroed for an example whose first frame (state 0, view 0) has <= 100 valid GT
pixels (VGGT's per-sequence gate). The paper's λ_p = 3 multiplies the result outside.

Difference from VGGT: VGGT averages over the *valid* sequences of a batch; we compute per
example and the trainer averages over all examples, so a gated example contributes 0.
"""

import jax
import jax.numpy as jnp

from artsplat_jax.geometry import extri_intri_to_pose_encoding, view_bins
from artsplat_jax.losses._masked import field


def _pose_terms(enc, gt, valid, cfg, prefix):
  """VGGT's stage-weighted L1 terms of encodings enc [T, S, V, 9] against gt [S, V, 9]."""
  if gt.shape != enc.shape[1:]:
    raise ValueError(f"{prefix}_loss: GT encoding {gt.shape} vs predicted {enc.shape[1:]}")
  n_stages = enc.shape[0]
  decay = jnp.asarray(cfg.stage_decay, enc.dtype) ** jnp.arange(n_stages - 1, -1, -1)
  diff = jnp.abs(enc.astype(jnp.float32) - gt[None])
  l_t = jnp.mean(jnp.minimum(diff[..., 0:3], 100.0), axis=(1, 2, 3))
  l_r = jnp.mean(diff[..., 3:7], axis=(1, 2, 3))
  l_fl = jnp.mean(diff[..., 7:9], axis=(1, 2, 3))

  def stages(x):
    return jnp.where(valid, jnp.sum(decay * x) / n_stages, 0.0)

  out = {f"{prefix}_T": stages(l_t), f"{prefix}_R": stages(l_r), f"{prefix}_FL": stages(l_fl)}
  out[prefix] = (
    cfg.weight_T * out[f"{prefix}_T"]
    + cfg.weight_R * out[f"{prefix}_R"]
    + cfg.weight_FL * out[f"{prefix}_FL"]
  )
  return out


def _encodings(preds, field_name, prefix):
  enc = field(preds, field_name)
  if enc is None or enc.ndim != 4 or enc.shape[-1] != 9:
    shape = None if enc is None else enc.shape
    raise ValueError(f"{prefix}_loss: {field_name} must be [T,S,V,9], got {shape}")
  return enc


def pose_loss(preds, batch, cfg):
  """Camera loss of one example.

  Args:
    preds: Predictions (or dict) with `pose_enc_list` [T, S, V, 9] (VGGT layout, xyzw quaternion).
    batch: dict with `extrinsics` [S, V, 3, 4] (canonical normalized w2c), `intrinsics`
      [S, V, 3, 3] (pixels), `images` [S, V, H, W, 3] (for H, W), `mask` [S, V, H, W].
    cfg: ConfigDict with `weight_T`, `weight_R`, `weight_FL`, `stage_decay`, `min_valid_pixels`.

  Returns:
    dict: pose_T, pose_R, pose_FL (stage-weighted, unweighted by w_*), pose (their weighted sum).
  """
  enc = _encodings(preds, "pose_enc_list", "pose")
  h, w = batch["images"].shape[-3], batch["images"].shape[-2]
  gt = extri_intri_to_pose_encoding(batch["extrinsics"], batch["intrinsics"], h, w)
  valid = jnp.sum(batch["mask"][0, 0]) > cfg.min_valid_pixels
  return _pose_terms(enc, gt, valid, cfg, "pose")


def pose_object_loss(preds, batch, cfg):
  """The same camera loss on the head's object-frame cameras (an auxiliary outside the paper).

  With `model.camera_object_frame` the camera head predicts every frame's camera in one shared
  object-centred frame and the relative cameras are composed from them; this term supervises
  those per-frame cameras directly against the GT cameras in the object's own frame (the
  renderer's normalized object frame, lengths / r̄: `object_extrinsics`), which makes each
  frame's pose a recognition task of its own image instead of only a relation to frame 0.
  Needs objects in a consistent canonical orientation (procedural and PartNet-Mobility objects
  are); the composed relative cameras do not depend on that frame.

  Args:
    preds: with `pose_enc_object_list` [T, S, V, 9].
    batch: `object_extrinsics` [S, V, 3, 4] (object-frame w2c, translation / r̄), `intrinsics`,
      `images`, `mask` as `pose_loss`.
    cfg: the `pose` sub-config (same weights, decay and first-frame gate).

  Returns:
    dict: pose_object_T, pose_object_R, pose_object_FL, pose_object.
  """
  enc = _encodings(preds, "pose_enc_object_list", "pose_object")
  if "object_extrinsics" not in batch:
    raise ValueError("pose_object_loss: the batch has no object_extrinsics (data.example)")
  h, w = batch["images"].shape[-3], batch["images"].shape[-2]
  gt = extri_intri_to_pose_encoding(batch["object_extrinsics"], batch["intrinsics"], h, w)
  valid = jnp.sum(batch["mask"][0, 0]) > cfg.min_valid_pixels
  return _pose_terms(enc, gt, valid, cfg, "pose_object")


# Width of the soft viewpoint targets, in bins: neighbouring bins share the credit, so a
# prediction one bin off costs less than one on the far side.
VIEW_BIN_SIGMA = 1.0


def pose_bins_loss(preds, batch, cfg=None):
  """Cross-entropy of the viewpoint bins (`model.camera_view_bins`, an auxiliary outside the
  paper) against the GT object-frame cameras' azimuth and elevation (geometry/view_bins.py),
  with soft targets of VIEW_BIN_SIGMA bins, averaged over the frames.

  Args:
    preds: with `view_logits_az` [S, V, A] and `view_logits_el` [S, V, E].
    batch: `object_extrinsics` [S, V, 3, 4] (object-frame w2c).
    cfg: unused (the term has no sub-config).

  Returns:
    dict: pose_bins_az, pose_bins_el (mean cross-entropies, nats), pose_bins (their sum).
  """
  del cfg
  la, le = field(preds, "view_logits_az"), field(preds, "view_logits_el")
  if la is None or le is None:
    raise ValueError("pose_bins_loss: the model has no viewpoint bins (set model.camera_view_bins)")
  if "object_extrinsics" not in batch:
    raise ValueError("pose_bins_loss: the batch has no object_extrinsics (data.example)")
  az, el = view_bins.view_angles(batch["object_extrinsics"][..., :3, :3])
  ta, te = view_bins.bin_targets(az, el, la.shape[-1], le.shape[-1], VIEW_BIN_SIGMA)
  ce_a = -jnp.mean(jnp.sum(ta * jax.nn.log_softmax(la, -1), -1))
  ce_e = -jnp.mean(jnp.sum(te * jax.nn.log_softmax(le, -1), -1))
  return {"pose_bins_az": ce_a, "pose_bins_el": ce_e, "pose_bins": ce_a + ce_e}


def pose_bins_rel_loss(preds, batch, cfg=None):
  """Cross-entropy of the relative-azimuth bins (`model.camera_view_bins_relative`, an auxiliary
  outside the paper) against the GT object-frame azimuth of each frame minus frame 0's
  (geometry/view_bins.py `relative_bin_targets`, soft targets of VIEW_BIN_SIGMA bins), averaged
  over frames 1..N−1 (frame 0's is 0 by definition).

  Args:
    preds: with `view_logits_rel` [S, V, A].
    batch: `object_extrinsics` [S, V, 3, 4] (object-frame w2c).
    cfg: unused.

  Returns:
    dict: pose_bins_rel (mean cross-entropy, nats; 0 for a single frame).
  """
  del cfg
  lr = field(preds, "view_logits_rel")
  if lr is None:
    raise ValueError(
      "pose_bins_rel_loss: the model has no relative bins (set model.camera_view_bins_relative)"
    )
  if "object_extrinsics" not in batch:
    raise ValueError("pose_bins_rel_loss: the batch has no object_extrinsics (data.example)")
  A = lr.shape[-1]
  az, _ = view_bins.view_angles(batch["object_extrinsics"][..., :3, :3])
  az, lr = az.reshape(-1), lr.reshape(-1, A)
  target = view_bins.relative_bin_targets(az[1:] - az[0], A, VIEW_BIN_SIGMA)
  ce = -jnp.sum(target * jax.nn.log_softmax(lr[1:], -1), -1)
  return {"pose_bins_rel": jnp.mean(ce) if ce.shape[0] else jnp.zeros((), jnp.float32)}
