"""Stage-2 articulation by GT parts and the rendering loss: moving state-0 Gaussians with a
perfect joint map lands them where the part is in state 1; gradients reach the joint map
through the rasterizer and are finite."""

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import pytest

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
from artsplat_jax.geometry.parts import gaussians_to_state, part_joints
from artsplat_jax.losses.render import render_loss
from artsplat_jax.model import Gaussians

S, V, H, W, K = 2, 1, 14, 14, 4


def scene():
  """Part 1 revolute about z through (0.1, 0, 2), part 2 prismatic along x; base static."""
  part = np.zeros((S, V, H, W), np.int32)
  part[..., :, 7:] = 1
  part[..., 10:, :7] = 2
  part[..., 0, :] = -1
  mask = part >= 0
  jt = np.array([0, 1, 2, 0], np.int32)
  axis = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0], [0, 0, 0]], np.float32)
  pivot = np.array([[0, 0, 0], [0.1, 0, 2.0], [0, 0, 0], [0, 0, 0]], np.float32)
  value = np.array([[0, 0.2, 0.05, 0], [0, 0.9, 0.25, 0]], np.float32)
  yy, xx = np.mgrid[0:H, 0:W]
  rest = np.stack([(xx - W / 2) / W, (yy - H / 2) / H, np.full((H, W), 2.0)], -1)
  rest = np.broadcast_to(rest, (S, V, H, W, 3)).astype(np.float32)
  lbl = np.clip(part, 0, None)
  sv = np.arange(S)[:, None, None, None]
  # Material point positions at each state: the rest pose articulated by the state's value.
  means, _ = geo.articulate(
    jnp.asarray(rest),
    jnp.tile(jnp.array([1.0, 0, 0, 0]), (S, V, H, W, 1)),
    jnp.asarray(jt[lbl]),
    jnp.asarray(axis[lbl]),
    jnp.asarray(pivot[lbl]),
    jnp.asarray(value[sv, lbl]),
  )
  jmap = np.zeros((S, V, H, W, JM_CHANNELS), np.float32)
  jmap[..., JM_TYPE] = np.eye(len(JointType))[jt[lbl]]
  jmap[..., JM_AXIS] = axis[lbl]
  jmap[..., JM_PIVOT] = pivot[lbl]
  for t in MOVING_TYPES:
    jmap[..., JOINT_INFO[t].value_channel] = np.where(jt[lbl] == t, value[sv, lbl], 0)
  batch = dict(part=jnp.asarray(part), mask=jnp.asarray(mask), joint_type=jnp.asarray(jt))
  return batch, jnp.asarray(jmap), means, rest, value


def test_part_joints_recover_table():
  batch, jmap, _, _, value = scene()
  pj = jax.jit(part_joints)(jmap, batch["part"], batch["mask"], batch["joint_type"])
  np.testing.assert_allclose(pj["axis"][1], [0, 0, 1], atol=1e-6)
  np.testing.assert_allclose(pj["pivot"][1], [0.1, 0, 2.0], atol=1e-6)
  np.testing.assert_allclose(pj["value"][:, 1:3], value[:, 1:3], atol=1e-6)
  assert not bool(pj["present"][0, 3])


def test_perfect_joint_map_moves_state0_onto_state1():
  batch, jmap, means, _, _ = scene()
  quats = jnp.tile(jnp.array([1.0, 0, 0, 0]), (S, V, H, W, 1))
  moved, mq = jax.jit(
    lambda m, q, j: gaussians_to_state(
      m, q, j, batch["part"], batch["mask"], batch["joint_type"], 1
    )
  )(means, quats, jmap)
  # State-0 Gaussians now sit where the same pixels' material is in state 1 (same rest grid).
  np.testing.assert_allclose(moved[0], means[1], atol=1e-5)
  np.testing.assert_allclose(moved[1], means[1], atol=1e-6)  # already in state 1
  # Revolute pixels' rotation changed by Δθ = 0.7 about z; others unchanged.
  rev = np.asarray(batch["part"][0] == 1)
  want = np.asarray(geo.quat_from_axis_angle(jnp.array([0.0, 0, 1]), 0.7))
  np.testing.assert_allclose(
    np.asarray(mq[0])[rev], np.broadcast_to(want, (rev.sum(), 4)), atol=1e-6
  )
  np.testing.assert_allclose(np.asarray(mq[0])[~rev], [[1, 0, 0, 0]] * int((~rev).sum()))


def _preds_and_batch():
  """(preds with the scene's Gaussians at identity cameras, batch with random images, the
  identity extrinsic [3, 4], the predicted K [3, 3] in VGGT's convention)."""
  batch, jmap, means, _, _ = scene()
  n = (S, V, H, W)
  rng = np.random.default_rng(0)
  g = Gaussians(
    means=means,
    quats=jnp.tile(jnp.array([1.0, 0, 0, 0]), n + (1,)),
    scales=jnp.full(n + (3,), 0.03),
    opacities=jnp.full(n, 0.9),
    sh=jnp.asarray(rng.normal(size=n + (4, 3)) * 0.5, jnp.float32),
  )
  f = 20.0
  K3 = jnp.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1]])
  eye = jnp.concatenate([jnp.eye(3), jnp.zeros((3, 1))], -1)
  preds = dict(
    gaussians=g,
    joint_map=jmap,
    extrinsics=jnp.broadcast_to(eye, (S, V, 3, 4)),
    intrinsics=jnp.broadcast_to(K3, (S, V, 3, 3)),
  )
  images = jnp.asarray(rng.random((S, V, H, W, 3)), jnp.float32)
  return preds, dict(batch, images=images), eye, K3


def test_render_loss_gradients_reach_joint_map():
  preds, b, _, _ = _preds_and_batch()
  batch, jmap = b, preds["joint_map"]
  cfg = ml_collections.ConfigDict(
    dict(lpips_weight=0.0, background=(1.0, 1.0, 1.0), gaussian_stride=1)
  )
  loss = lambda j: render_loss(dict(preds, joint_map=j), b, cfg)["rgb"]
  val, grad = jax.jit(jax.value_and_grad(loss))(jmap)
  assert np.isfinite(float(val))
  grad = np.asarray(grad)
  assert np.all(np.isfinite(grad))
  # θ of the revolute part and d of the prismatic part both move Gaussians: non-zero gradient.
  assert np.abs(grad[..., 9][np.asarray(batch["part"]) == 1]).sum() > 0
  assert np.abs(grad[..., 10][np.asarray(batch["part"]) == 2]).sum() > 0


def test_held_out_views_render_at_their_gt_cameras():
  preds, b, eye, K3 = _preds_and_batch()
  cfg = ml_collections.ConfigDict(
    dict(lpips_weight=0.0, background=(1.0, 1.0, 1.0), gaussian_stride=1, target_weight=0.5)
  )
  # two held-out views per state: the input camera itself (GT K in the pixel-centre
  # convention = the predicted VGGT K + 0.5) and one turned by 10° about y
  K_gt = geo.vggt_to_pixel_center_K(K3)
  turn = jnp.concatenate(
    [geo.rodrigues(jnp.array([0.0, 1.0, 0.0]), jnp.radians(10.0)), jnp.zeros((3, 1))], -1
  )
  t_ext = jnp.broadcast_to(jnp.stack([eye, turn]), (S, 2, 3, 4))
  t_K = jnp.broadcast_to(K_gt, (S, 2, 3, 3))
  from artsplat_jax.losses.render import render_states

  own, _ = render_states(preds, b, cfg)
  tb = dict(b, target_extrinsics=t_ext, target_intrinsics=t_K)
  shown, _ = render_states(preds, tb, cfg, targets=True)
  np.testing.assert_allclose(shown[:, 0], own[:, 0], atol=1e-6)  # same camera, same image
  assert float(jnp.abs(shown[:, 1] - own[:, 0]).max()) > 0.05  # the turned one differs
  # the loss adds target_weight x the held-out MSE, and its gradient reaches the Gaussians
  targets = jnp.concatenate([b["images"], b["images"]], axis=1)
  tb = dict(tb, target_images=targets)
  out = render_loss(preds, tb, cfg)
  want = float(jnp.mean((shown - targets) ** 2))
  np.testing.assert_allclose(float(out["rgb_target_mse"]), want, rtol=1e-5)
  np.testing.assert_allclose(float(out["rgb"]), float(out["rgb_mse"]) + 0.5 * want, rtol=1e-5)

  def held_out(opac):
    g = preds["gaussians"].replace(opacities=opac)
    return render_loss(dict(preds, gaussians=g), tb, cfg)["rgb_target_mse"]

  grad = jax.jit(jax.grad(held_out))(preds["gaussians"].opacities)
  assert np.all(np.isfinite(np.asarray(grad))) and float(jnp.abs(grad).sum()) > 0
  with pytest.raises(ValueError, match="num_target_views"):
    render_loss(preds, b, cfg)
