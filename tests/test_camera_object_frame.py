"""The object-frame camera option (issue 13): the data's object-frame cameras, the model's
composed relative cameras, and the auxiliary camera loss on the per-frame cameras."""

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np

from artsplat_jax import geometry as g
from artsplat_jax.data.example import assemble_example
from artsplat_jax.losses import compute_losses, pose_object_loss
from artsplat_jax.model import ModelConfig, apply, init

H = W = 28


def _cameras(rng, n):
  q = rng.normal(size=(n, 4))
  q /= np.linalg.norm(q, axis=-1, keepdims=True)
  R = np.asarray(g.quat_to_rotmat(jnp.asarray(q, jnp.float32)))
  centres = rng.normal(size=(n, 3)) * 0.2 + np.array([0.0, 0.0, 0.0])
  # cameras 3 units from the origin, looking roughly at it: t = -R c with c 3 units out
  c = 3.0 * R[:, 2, :] * -1.0 + centres
  t = -np.einsum("nij,nj->ni", R, c)
  return np.concatenate([R, t[..., None]], -1).astype(np.float32)


def _example(seed=0, S=2, V=2):
  rng = np.random.default_rng(seed)
  depth = np.zeros((S, V, H, W), np.float32)
  depth[:, :, 6:22, 6:22] = 3.0 + rng.random((S, V, 16, 16)).astype(np.float32) * 0.1
  K = np.broadcast_to(np.array([[30.0, 0, 14], [0, 30.0, 14], [0, 0, 1]], np.float32), (S, V, 3, 3))
  rgb = (rng.random((S, V, H, W, 3)) * 255).astype(np.uint8)
  part = np.where(depth > 0, 0, -1)
  ext = _cameras(rng, S * V).reshape(S, V, 3, 4)
  ex = assemble_example(
    rgb,
    depth,
    part,
    ext,
    K,
    np.array([1]),
    np.array([[0.0, 0.0, 1.0]]),
    np.array([[0.1, 0.0, 0.0]]),
    np.array([[0.0], [0.5]]),
    np.array([[0.0], [1.0]]),
    max_parts=4,
  )
  return ex, ext


def test_object_extrinsics_are_the_input_cameras_and_compose_to_the_relative_ones():
  ex, ext = _example()
  oe = ex["object_extrinsics"]
  np.testing.assert_allclose(oe[..., :3], ext[..., :3], atol=1e-6)
  np.testing.assert_allclose(oe[..., 3] * ex["rbar"], ext[..., 3], rtol=1e-5, atol=1e-5)
  rel = g.compose_extrinsics(
    jnp.asarray(oe.reshape(-1, 3, 4)), g.invert_extrinsics(jnp.asarray(oe[0, 0]))[None]
  )
  np.testing.assert_allclose(np.asarray(rel).reshape(oe.shape), ex["extrinsics"], atol=2e-5)


def _loss_cfg():
  c = ml_collections.ConfigDict()
  c.weights = dict(pose=3.0, pose_object=3.0)
  c.pose = dict(weight_T=1.0, weight_R=1.0, weight_FL=0.5, stage_decay=0.6, min_valid_pixels=10)
  return c


def test_pose_object_loss_is_zero_at_the_gt_and_positive_elsewhere():
  ex, _ = _example(1)
  cfg = _loss_cfg()
  gt = g.extri_intri_to_pose_encoding(
    jnp.asarray(ex["object_extrinsics"]), jnp.asarray(ex["intrinsics"]), H, W
  )
  preds = dict(pose_enc_object_list=jnp.stack([gt] * 3))
  out = pose_object_loss(preds, ex, cfg.pose)
  assert float(out["pose_object"]) < 1e-6
  # the composed relative cameras of the GT object-frame cameras are the GT relative cameras
  rel = g.pose_encoding_relative_to_first(gt.reshape(-1, 9)).reshape(gt.shape)
  want = g.extri_intri_to_pose_encoding(
    jnp.asarray(ex["extrinsics"]), jnp.asarray(ex["intrinsics"]), H, W
  )
  np.testing.assert_allclose(np.asarray(rel), np.asarray(want), atol=5e-5)
  off = dict(pose_enc_object_list=jnp.stack([gt.at[..., 3].add(0.3)] * 3))
  assert float(pose_object_loss(off, ex, cfg.pose)["pose_object"]) > 0.01


def test_model_composes_relative_cameras_and_the_loss_reaches_the_camera_head():
  cfg = ModelConfig.tiny(
    img_size=H,
    camera_object_frame=True,
    use_gaussian_head=False,
    use_joint_head=False,
  )
  graphdef, params = init(cfg, seed=0)
  ex, _ = _example(2)
  images = jnp.asarray(ex["images"])
  out = apply(graphdef, params, images)
  obj = out.pose_enc_object_list
  assert obj.shape == out.pose_enc_list.shape
  T, S, V, _ = obj.shape
  rel = g.pose_encoding_relative_to_first(obj.reshape(T, S * V, 9)).reshape(obj.shape)
  np.testing.assert_allclose(np.asarray(out.pose_enc_list), np.asarray(rel), atol=1e-6)
  np.testing.assert_allclose(np.asarray(out.pose_enc[0, 0, :7]), [0, 0, 0, 0, 0, 0, 1], atol=1e-6)
  batch = {k: jnp.asarray(v) for k, v in ex.items()}

  def loss(p):
    return compute_losses(apply(graphdef, p, images), batch, _loss_cfg())["total"]

  grads = jax.grad(loss)(params)
  cam = [x for path, x in jax.tree_util.tree_leaves_with_path(grads) if "camera_head" in str(path)]
  assert cam and all(np.isfinite(np.asarray(x)).all() for x in cam)
  assert max(float(jnp.abs(x).max()) for x in cam) > 0


def test_points_loss_in_the_object_frame():
  import pytest

  from artsplat_jax.data.example import world_points
  from artsplat_jax.losses import points_loss

  ex, _ = _example(3)
  cfg = ml_collections.ConfigDict(
    dict(gamma=1.0, alpha=0.2, quantile=0.98, min_elements=10, normal_scales=2, frame="object")
  )
  # the object-frame points computed independently: unproject the (normalized) depth through
  # the object-frame cameras
  obj_pts = world_points(ex["depth"], ex["object_extrinsics"], ex["intrinsics"])
  conf = np.ones(ex["mask"].shape, np.float32)
  right = points_loss(dict(world_points=obj_pts, world_points_conf=conf), ex, cfg)
  assert float(right["points_reg"]) < 1e-4 and float(right["points_normal"]) < 1e-4
  # the camera-0-frame points are wrong in the object frame (and right in the default frame)
  wrong = points_loss(dict(world_points=ex["points"], world_points_conf=conf), ex, cfg)
  assert float(wrong["points_reg"]) > 0.05
  cfg.frame = "first"
  first = points_loss(dict(world_points=ex["points"], world_points_conf=conf), ex, cfg)
  assert float(first["points_reg"]) < 1e-6
  cfg.frame = "camera"
  with pytest.raises(ValueError, match="frame must be"):
    points_loss(dict(world_points=ex["points"], world_points_conf=conf), ex, cfg)
