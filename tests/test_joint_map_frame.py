"""The view-frame joint map option (issue 13, `ModelConfig.joint_map_frame="view"`): each frame's
joint head predicts in its own camera frame and `geometry.joint_map_to_world` composes it to
camera 0's with the predicted camera."""

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
from test_camera_object_frame import H, _example

from artsplat_jax import geometry as g
from artsplat_jax.geometry.joints import JM_AXIS, JM_PIVOT, JM_TYPE
from artsplat_jax.losses import compute_losses
from artsplat_jax.model import ModelConfig, apply, init
from artsplat_jax.model import artsplat as model_mod


def _rigid(rng, n):
  q = rng.normal(size=(n, 4))
  q /= np.linalg.norm(q, axis=-1, keepdims=True)
  R = np.asarray(g.quat_to_rotmat(jnp.asarray(q, jnp.float32)), np.float64)
  t = rng.normal(size=(n, 3))
  return R, t, np.concatenate([R, t[..., None]], -1).astype(np.float32)


def _world_maps(rng, n):
  jm = np.zeros((n, 11))
  jm[np.arange(n), rng.integers(0, 3, n)] = 1.0
  a = rng.normal(size=(n, 3))
  jm[:, JM_AXIS] = a / np.linalg.norm(a, axis=-1, keepdims=True)
  jm[:, JM_PIVOT] = rng.normal(size=(n, 3))
  jm[:, 9:] = rng.normal(size=(n, 2))
  return jm


def test_joint_map_to_world_undoes_the_camera_transform():
  rng = np.random.default_rng(0)
  n = 64
  R, t, ext = _rigid(rng, n)
  world = _world_maps(rng, n)
  cam = world.copy()
  cam[:, JM_AXIS] = np.einsum("nij,nj->ni", R, world[:, JM_AXIS])
  # the camera-frame pivot is any point of the camera-frame axis line
  lam = rng.normal(size=(n, 1))
  cam[:, JM_PIVOT] = np.einsum("nij,nj->ni", R, world[:, JM_PIVOT] + lam * world[:, JM_AXIS]) + t
  got = np.asarray(g.joint_map_to_world(jnp.asarray(cam, jnp.float32), jnp.asarray(ext)))
  np.testing.assert_allclose(got[:, JM_AXIS], world[:, JM_AXIS], atol=1e-5)
  np.testing.assert_allclose(np.linalg.norm(got[:, JM_AXIS], axis=-1), 1.0, atol=1e-5)
  d = g.perpendicular_distance(
    jnp.asarray(got[:, JM_PIVOT]), jnp.asarray(world[:, JM_PIVOT]), jnp.asarray(world[:, JM_AXIS])
  )
  assert float(jnp.max(d)) < 1e-4
  c32 = cam.astype(np.float32)
  np.testing.assert_array_equal(got[:, JM_TYPE], c32[:, JM_TYPE])
  np.testing.assert_array_equal(got[:, 9:], c32[:, 9:])
  # per-pixel broadcasting ([N, H, W, 11] with extri[:, None, None]) is the per-row map
  img = np.broadcast_to(cam[:, None, None], (n, 2, 3, 11)).astype(np.float32)
  big = np.asarray(g.joint_map_to_world(jnp.asarray(img), jnp.asarray(ext)[:, None, None]))
  np.testing.assert_allclose(big, np.broadcast_to(got[:, None, None], big.shape), atol=1e-6)


def test_joint_map_to_world_is_jit_vmap_and_grad_safe_at_zero_axes():
  rng = np.random.default_rng(1)
  _, _, ext = _rigid(rng, 5)
  jm = jnp.zeros((5, 11), jnp.float32)  # static / background pixels: zero axis and pivot
  out = jax.jit(g.joint_map_to_world)(jm, jnp.asarray(ext))
  np.testing.assert_array_equal(np.asarray(out[:, JM_AXIS]), 0.0)
  vm = jax.vmap(g.joint_map_to_world)(jm, jnp.asarray(ext))
  np.testing.assert_allclose(np.asarray(vm), np.asarray(out), atol=1e-6)
  gj, ge = jax.grad(lambda a, e: jnp.sum(g.joint_map_to_world(a, e) ** 2), argnums=(0, 1))(
    jm, jnp.asarray(ext)
  )
  assert np.isfinite(np.asarray(gj)).all() and np.isfinite(np.asarray(ge)).all()


def _cfg(frame):
  return ModelConfig.tiny(
    img_size=H, camera_object_frame=True, use_gaussian_head=False, joint_map_frame=frame
  )


def test_the_model_composes_view_frame_joint_maps_with_its_cameras(monkeypatch):
  graphdef, params = init(_cfg("view"), seed=0)
  ex, _ = _example(3)
  images = jnp.asarray(ex["images"])
  seen = {}
  real_points, real_compose = model_mod.depth_to_camera_points, model_mod.joint_map_to_world

  def points(depth, intri):
    seen["points"] = (depth, intri)
    return real_points(depth, intri)

  def compose(jm, extri):
    seen["compose"] = (jm, extri)
    return real_compose(jm, extri)

  monkeypatch.setattr(model_mod, "depth_to_camera_points", points)
  monkeypatch.setattr(model_mod, "joint_map_to_world", compose)
  out = apply(graphdef, params, images)
  S, V = images.shape[:2]
  depth, intri = seen["points"]
  np.testing.assert_allclose(np.asarray(depth), np.asarray(out.depth).reshape(depth.shape))
  np.testing.assert_allclose(np.asarray(intri), np.asarray(out.intrinsics).reshape(-1, 3, 3))
  raw, extri = seen["compose"]
  np.testing.assert_allclose(
    np.asarray(extri[:, 0, 0]), np.asarray(out.extrinsics).reshape(-1, 3, 4), atol=1e-6
  )
  np.testing.assert_allclose(
    np.asarray(out.joint_map).reshape(raw.shape),
    np.asarray(real_compose(raw, extri)),
    atol=1e-6,
  )
  # frame 0's camera is exactly the identity: its map is the head's own, and the "first"
  # model with the same parameters (fed the same points there) agrees on it
  np.testing.assert_allclose(
    np.asarray(out.joint_map[0, 0]), np.asarray(raw[0]), rtol=1e-5, atol=1e-5
  )
  first = apply(init(_cfg("first"), seed=0)[0], params, images)
  np.testing.assert_allclose(
    np.asarray(first.joint_map[0, 0]), np.asarray(out.joint_map[0, 0]), rtol=1e-4, atol=1e-5
  )
  assert not np.allclose(np.asarray(first.joint_map[0, 1]), np.asarray(out.joint_map[0, 1]))


def _joint_loss_cfg():
  c = ml_collections.ConfigDict()
  c.weights = dict(joint=5.0)
  c.joint = dict(huber_delta_theta=1.0, huber_delta_d=1.0, type_balance=False)
  return c


def test_the_joint_loss_does_not_move_the_camera_in_view_frame_mode():
  graphdef, params = init(_cfg("view"), seed=0)
  ex, _ = _example(4)
  images = jnp.asarray(ex["images"])
  batch = {k: jnp.asarray(v) for k, v in ex.items()}

  def joint(p):
    return compute_losses(apply(graphdef, p, images), batch, _joint_loss_cfg())["joint"]

  grads = jax.grad(joint)(params)
  leaves = jax.tree_util.tree_leaves_with_path(grads)
  cam = [x for path, x in leaves if "camera_head" in str(path)]
  head = [x for path, x in leaves if "joint_head" in str(path)]
  assert cam and all(float(jnp.abs(x).max()) == 0.0 for x in cam)
  assert max(float(jnp.abs(x).max()) for x in head) > 0
