"""Loss-test fixtures shared by tests/test_losses_*.py: a config, a hand-built example and the
predictions that are exactly right for it."""

import jax.numpy as jnp
import ml_collections
import numpy as np

from artsplat_jax import geometry as geo
from artsplat_jax.geometry.joints import (
  JM_AXIS,
  JM_CHANNELS,
  JM_PIVOT,
  JM_TYPE,
  JOINT_INFO,
  MOVING_TYPES,
  JointType,
)

S, V, H, W, K = 2, 2, 14, 14, 4


def loss_cfg():
  c = ml_collections.ConfigDict()
  c.weights = dict(pose=3.0, depth=3.0, joint=5.0, consist=0.5, smooth=0.1, rgb=0.0)
  c.pose = dict(weight_T=1.0, weight_R=1.0, weight_FL=0.5, stage_decay=0.6, min_valid_pixels=100)
  c.depth = dict(gamma=1.0, alpha=0.2, quantile=0.98, min_elements=1000, grad_scales=4)
  c.joint = dict(huber_delta_theta=1.0, huber_delta_d=1.0)
  c.smooth = dict(channels=None)
  c.rgb = dict(lpips_weight=0.0, background=(1.0, 1.0, 1.0), gaussian_stride=1)
  return c


def make_example(seed=0):
  """A synthetic example: left image half = base, right top = revolute part 1, right bottom =
  prismatic part 2, one background row. Consistent GT joint map from the part table."""
  rng = np.random.default_rng(seed)
  part = np.zeros((S, V, H, W), np.int32)
  part[..., :, W // 2 :] = 1
  part[..., H // 2 :, W // 2 :] = 2
  part[..., 0, :] = -1
  mask = part >= 0
  jt = np.array([0, 1, 2, 0], np.int32)
  axis = np.zeros((K, 3), np.float32)
  axis[1] = [0, 0, 1]
  axis[2] = [1, 0, 0]
  pivot = np.zeros((K, 3), np.float32)
  pivot[1] = [0.2, 0.1, 0.0]
  value = np.array([[0, 0.3, 0.1, 0], [0, 0.9, 0.4, 0]], np.float32)  # [S, K]
  jmap = np.zeros((S, V, H, W, JM_CHANNELS), np.float32)
  lbl = np.clip(part, 0, None)
  jmap[..., JM_TYPE] = np.eye(len(JointType), dtype=np.float32)[jt[lbl]]
  jmap[..., JM_AXIS] = axis[lbl]
  jmap[..., JM_PIVOT] = pivot[lbl]
  sv = np.arange(S)[:, None, None, None]
  for t in MOVING_TYPES:
    jmap[..., JOINT_INFO[t].value_channel] = np.where(jt[lbl] == t, value[sv, lbl], 0)
  jmap[~mask] = 0
  depth = (1.0 + rng.random((S, V, H, W))).astype(np.float32) * mask
  ang = rng.normal(size=(S, V, 3)) * 0.3
  ang[0, 0] = 0
  R = np.asarray(geo.rodrigues(jnp.asarray(ang, jnp.float32), jnp.linalg.norm(ang, axis=-1)))
  t = rng.normal(size=(S, V, 3)).astype(np.float32) * 0.5
  t[0, 0] = 0
  extr = np.concatenate([R, t[..., None]], -1).astype(np.float32)
  K_ = np.array([[20.0, 0, W / 2], [0, 21.0, H / 2], [0, 0, 1]], np.float32)
  intr = np.broadcast_to(K_, (S, V, 3, 3)).copy()
  batch = dict(
    images=rng.random((S, V, H, W, 3)).astype(np.float32),
    depth=depth,
    mask=mask,
    part=part,
    joint_map=jmap,
    joint_type=jt,
    part_valid=np.array([1, 1, 1, 0], bool),
    extrinsics=extr,
    intrinsics=intr,
  )
  return {k: jnp.asarray(v) for k, v in batch.items()}


def perfect_preds(batch, n_iter=4):
  h, w = batch["images"].shape[2:4]
  enc = geo.extri_intri_to_pose_encoding(batch["extrinsics"], batch["intrinsics"], h, w)
  jm = batch["joint_map"]
  # Logits: a large margin on the GT class so CE ~ 0.
  jm = jm.at[..., 0:3].set(jnp.where(jm[..., 0:3] > 0.5, 30.0, -30.0))
  return dict(
    pose_enc_list=jnp.broadcast_to(enc, (n_iter,) + enc.shape),
    depth=batch["depth"],
    depth_conf=jnp.ones_like(batch["depth"]),
    joint_map=jm,
  )
