"""Stage-1 loss terms: exact values on hand-built cases, zeros at the optimum and on empty
masks, finite gradients, jit/vmap, and VGGT's quantile filter against a numpy re-statement."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers.losses import H, S, V, W, loss_cfg, make_example, perfect_preds

from artsplat_jax.losses import (
  compute_losses,
  consistency_loss,
  depth_loss,
  gradient_loss,
  joint_loss,
  pose_loss,
  smooth_loss,
)
from artsplat_jax.losses._masked import huber, quantile_filtered_mean


def test_perfect_predictions_give_zero_or_floor():
  b = make_example()
  p = perfect_preds(b)
  # The mask gate of the pose loss needs > 100 valid pixels in frame 0; 14x14 minus 1 row has 182.
  cfg = loss_cfg()
  out = jax.jit(lambda p, b: compute_losses(p, b, cfg))(p, b)
  for k in (
    "pose_T",
    "pose_R",
    "pose_FL",
    "depth_reg",
    "depth_grad",
    "joint_axis",
    "joint_pivot",
    "joint_theta",
    "joint_d",
    "consist",
  ):
    assert abs(float(out[k])) < 1e-5, (k, out[k])
  assert float(out["joint_type"]) < 1e-10
  # conf = 1 exactly: conf term = e·1 − 0.2·log 1 = 0.
  assert abs(float(out["depth_conf"])) < 1e-6
  # The GT joint map is piecewise constant per part and frame: TV is 0 at the GT.
  assert float(out["smooth"]) == 0.0


def test_pose_loss_values_and_stage_weights():
  b = make_example()
  p = perfect_preds(b, n_iter=3)
  enc = p["pose_enc_list"]
  # Offset translation x by 0.5 in every iteration, fov by 0.1 in the last one only.
  enc = enc.at[..., 0].add(0.5).at[2, ..., 7].add(0.1)
  out = pose_loss(dict(pose_enc_list=enc), b, loss_cfg().pose)
  w = np.array([0.36, 0.6, 1.0])
  np.testing.assert_allclose(out["pose_T"], (w * (0.5 / 3)).sum() / 3, rtol=1e-5)
  np.testing.assert_allclose(out["pose_FL"], 1.0 * (0.1 / 2) / 3, rtol=1e-4)
  np.testing.assert_allclose(out["pose_R"], 0.0, atol=1e-6)
  np.testing.assert_allclose(out["pose"], out["pose_T"] + 0.5 * out["pose_FL"], rtol=1e-6)
  # Translation error elements are clamped at 100.
  big = pose_loss(dict(pose_enc_list=p["pose_enc_list"].at[..., 1].add(1e4)), b, loss_cfg().pose)
  np.testing.assert_allclose(big["pose_T"], (w * (100 / 3)).sum() / 3 / 4 * 4, rtol=1e-5)


def test_pose_loss_gated_by_first_frame_pixels():
  b = make_example()
  b["mask"] = b["mask"].at[0, 0].set(False)
  p = perfect_preds(b)
  p["pose_enc_list"] = p["pose_enc_list"] + 1.0
  out = pose_loss(p, b, loss_cfg().pose)
  assert float(out["pose"]) == 0.0


def test_depth_loss_values():
  b = make_example()
  cfg = loss_cfg().depth
  pred = b["depth"] + 0.1 * b["mask"]
  conf = jnp.full_like(pred, 2.0)
  out = depth_loss(dict(depth=pred, depth_conf=conf), b, cfg)
  # 728 valid pixels <= 1000: no quantile filtering, plain masked means.
  np.testing.assert_allclose(out["depth_reg"], 0.1, rtol=1e-5)
  np.testing.assert_allclose(out["depth_conf"], 0.1 * 2 - 0.2 * np.log(2.0), rtol=1e-5)
  # A constant offset on the foreground has zero gradient except across the bg boundary, where
  # the mask of both neighbours removes it: 0.
  np.testing.assert_allclose(out["depth_grad"], 0.0, atol=1e-7)


def grad_loss_numpy(pred, gt, mask, scales=4):
  tot = 0.0
  for k in range(scales):
    s = 2**k
    p, g, m = pred[:, ::s, ::s], gt[:, ::s, ::s], mask[:, ::s, ::s].astype(np.float64)
    d = m * (p - g)
    gx = np.minimum(np.abs(np.diff(d, axis=2)) * m[:, :, 1:] * m[:, :, :-1], 100)
    gy = np.minimum(np.abs(np.diff(d, axis=1)) * m[:, 1:] * m[:, :-1], 100)
    tot += (gx.sum() + gy.sum()) / m.sum() if m.sum() > 0 else 0.0
  return tot / scales


def test_gradient_loss_matches_numpy():
  rng = np.random.default_rng(1)
  pred, gt = rng.random((3, 17, 23)), rng.random((3, 17, 23))
  mask = rng.random((3, 17, 23)) > 0.3
  got = gradient_loss(
    jnp.asarray(pred, jnp.float32), jnp.asarray(gt, jnp.float32), jnp.asarray(mask)
  )
  np.testing.assert_allclose(got, grad_loss_numpy(pred, gt, mask), rtol=1e-5)


def filter_numpy(v, q=0.98, min_el=1000, hard_max=100):
  """VGGT's filter_by_quantile restated on a 1-D numpy array of the valid values."""
  if v.size <= min_el:
    return v.mean() if v.size else 0.0
  v = np.minimum(v, hard_max)
  t = min(np.sort(v)[int(np.round(q * (v.size - 1)))], hard_max)
  keep = v[v < t]
  return keep.mean() if keep.size > min_el else v.mean()


@pytest.mark.parametrize("n_valid", [0, 500, 1001, 3000])
def test_quantile_filter_matches_numpy(n_valid):
  rng = np.random.default_rng(n_valid)
  vals = rng.exponential(size=4000).astype(np.float32)
  vals[:5] = 500.0  # outliers beyond hard_max
  mask = np.zeros(4000, bool)
  mask[rng.permutation(4000)[:n_valid]] = True
  got = quantile_filtered_mean(jnp.asarray(vals), jnp.asarray(mask))
  np.testing.assert_allclose(got, filter_numpy(vals[mask]), rtol=1e-5)


def test_joint_loss_values():
  b = make_example()
  p = perfect_preds(b)
  jm = p["joint_map"]
  # theta off by 2 on revolute pixels -> Huber(δ=1) = 1.5; d off by 0.5 on prismatic -> 0.125.
  jm = jm.at[..., 9].add(2.0 * (b["joint_map"][..., 1] > 0.5))
  jm = jm.at[..., 10].add(0.5 * (b["joint_map"][..., 2] > 0.5))
  # Pivot of part 1 slid along its axis (z): no d_perp; then moved 0.3 in x: d_perp = 0.3.
  rev = (b["joint_map"][..., 1] > 0.5)[..., None]
  jm = jm.at[..., 6:9].add(rev * jnp.array([0.3, 0.0, 5.0]))
  out = joint_loss(dict(joint_map=jm), b, loss_cfg().joint)
  np.testing.assert_allclose(out["joint_theta"], 1.5, rtol=1e-6)
  np.testing.assert_allclose(out["joint_d"], 0.125, rtol=1e-6)
  np.testing.assert_allclose(out["joint_pivot"], 0.3, rtol=1e-5)
  # Uniform logits: CE = log 3 on every foreground pixel.
  out = joint_loss(dict(joint_map=jm.at[..., 0:3].set(0.0)), b, loss_cfg().joint)
  np.testing.assert_allclose(out["joint_type"], np.log(3.0), rtol=1e-5)


def test_joint_value_terms_as_smooth_l1():
  """`theta_beta` / `d_beta`: the value terms become Huber(beta) / beta (slope 1 beyond beta),
  the paper's Huber(δ=1) when unset; the gradient per prismatic pixel no longer shrinks with
  the residual."""
  b = make_example()
  p = perfect_preds(b)
  pri = b["joint_map"][..., 2] > 0.5
  rev = b["joint_map"][..., 1] > 0.5
  jm = p["joint_map"].at[..., 10].add(0.05 * pri).at[..., 9].add(0.3 * rev)
  paper = joint_loss(dict(joint_map=jm), b, loss_cfg().joint)
  np.testing.assert_allclose(paper["joint_d"], 0.5 * 0.05**2, rtol=1e-5)
  np.testing.assert_allclose(paper["joint_theta"], 0.5 * 0.3**2, rtol=1e-5)
  cfg = loss_cfg().joint
  cfg.d_beta, cfg.theta_beta = 0.01, 0.05
  out = joint_loss(dict(joint_map=jm), b, cfg)
  np.testing.assert_allclose(out["joint_d"], 0.05 - 0.005, rtol=1e-5)  # |e| - beta / 2
  np.testing.assert_allclose(out["joint_theta"], 0.3 - 0.025, rtol=1e-5)
  small = p["joint_map"].at[..., 10].add(0.004 * pri)  # within beta: e² / (2 beta)
  np.testing.assert_allclose(
    joint_loss(dict(joint_map=small), b, cfg)["joint_d"], 0.004**2 / 0.02, rtol=1e-4
  )
  n_pri = float(jnp.sum(pri & b["mask"]))
  for c, slope in ((loss_cfg().joint, 0.05), (cfg, 1.0)):
    g = jax.grad(lambda j, c=c: joint_loss(dict(joint_map=j), b, c)["joint_d"])(jm)
    np.testing.assert_allclose(float(jnp.max(g[..., 10])) * n_pri, slope, rtol=1e-4)
  # finite at zero residual and with no prismatic pixel
  b0 = dict(b, mask=jnp.zeros_like(b["mask"]))
  g = jax.grad(lambda j: joint_loss(dict(joint_map=j), b0, cfg)["joint"])(p["joint_map"])
  assert np.all(np.isfinite(np.asarray(g)))
  cfg.d_beta = 0.0
  with pytest.raises(ValueError, match="d_beta must be > 0"):
    joint_loss(dict(joint_map=jm), b, cfg)


def test_huber():
  x = jnp.array([-3.0, -1.0, 0.0, 0.5, 2.0])
  np.testing.assert_allclose(huber(x), [2.5, 0.5, 0.0, 0.125, 1.5])


def test_consistency_loss_value():
  b = make_example()
  p = perfect_preds(b)
  jm = p["joint_map"]
  # Shift state 1's axis prediction of part 1 by (0.3, 0.4, 0): ‖Δμ‖ = 0.5 for part 1, 0 for 2.
  sel = (b["part"] == 1)[..., None] & (jnp.arange(S) == 1)[:, None, None, None, None]
  jm = jm.at[..., 3:6].add(sel * jnp.array([0.3, 0.4, 0.0]))
  out = consistency_loss(dict(joint_map=jm), b, None)
  np.testing.assert_allclose(out["consist"], 0.25, rtol=1e-5)
  # A part absent from one state is not in P.
  b2 = dict(b, part=b["part"].at[1].set(jnp.where(b["part"][1] == 2, 0, b["part"][1])))
  out = consistency_loss(dict(joint_map=jm), b2, None)
  np.testing.assert_allclose(out["consist"], 0.5, rtol=1e-5)


def test_smooth_loss_respects_part_boundaries():
  b = make_example()
  jm = jnp.zeros((S, V, H, W, 11))
  # Different constant per part: all differences are across boundaries -> 0.
  jm = jm.at[..., 9].set(b["part"].astype(jnp.float32) * 7.0)
  assert float(smooth_loss(dict(joint_map=jm), b, loss_cfg().smooth)["smooth"]) == 0.0
  # A ramp along x inside parts: every same-part x pair differs by 1, y pairs by 0.
  ramp = jnp.broadcast_to(jnp.arange(W, dtype=jnp.float32), (S, V, H, W))
  out = smooth_loss(dict(joint_map=jm.at[..., 10].set(ramp)), b, loss_cfg().smooth)
  part = np.where(np.asarray(b["mask"]), np.asarray(b["part"]), -1)
  nx = ((part[..., 1:] == part[..., :-1]) & (part[..., 1:] >= 0)).sum()
  ny = ((part[..., 1:, :] == part[..., :-1, :]) & (part[..., 1:, :] >= 0)).sum()
  np.testing.assert_allclose(out["smooth"], nx / (nx + ny), rtol=1e-6)


def test_empty_masks_zero_and_finite_grads():
  b = make_example()
  b["mask"] = jnp.zeros_like(b["mask"])
  b["part"] = jnp.full_like(b["part"], -1)
  b["joint_map"] = jnp.zeros_like(b["joint_map"])
  p = perfect_preds(make_example())
  p["joint_map"] = jnp.zeros_like(p["joint_map"])  # zero axis: the d_perp normalization at 0
  cfg = loss_cfg()

  def total(p):
    return compute_losses(p, b, cfg)["total"]

  out = jax.jit(lambda p: compute_losses(p, b, cfg))(p)
  for k, v in out.items():
    assert np.isfinite(float(v)), k
  assert float(out["total"]) == 0.0
  g = jax.jit(jax.grad(total))(p)
  for leaf in jax.tree.leaves(g):
    assert np.all(np.isfinite(np.asarray(leaf)))


def test_jit_vmap_grad_random_preds():
  batch = [make_example(i) for i in range(2)]
  bb = jax.tree.map(lambda *x: jnp.stack(x), *batch)
  rng = np.random.default_rng(3)
  preds = dict(
    pose_enc_list=jnp.asarray(rng.normal(size=(2, 4, S, V, 9)), jnp.float32),
    depth=jnp.asarray(rng.random((2, S, V, H, W)), jnp.float32),
    depth_conf=jnp.asarray(1 + rng.random((2, S, V, H, W)), jnp.float32),
    joint_map=jnp.asarray(rng.normal(size=(2, S, V, H, W, 11)), jnp.float32),
  )
  cfg = loss_cfg()
  f = jax.jit(jax.vmap(lambda p, b: compute_losses(p, b, cfg)["total"]))
  vals = f(preds, bb)
  assert vals.shape == (2,) and np.all(np.isfinite(np.asarray(vals)))
  single = compute_losses(jax.tree.map(lambda x: x[1], preds), batch[1], cfg)["total"]
  np.testing.assert_allclose(vals[1], single, rtol=1e-5)
  g = jax.jit(
    jax.grad(lambda p: jnp.sum(jax.vmap(lambda p, b: compute_losses(p, b, cfg)["total"])(p, bb)))
  )(preds)
  for leaf in jax.tree.leaves(g):
    assert np.all(np.isfinite(np.asarray(leaf)))
    assert np.any(np.asarray(leaf) != 0)


def test_bad_input_raises():
  b = make_example()
  with pytest.raises(ValueError, match="joint_loss"):
    joint_loss(dict(joint_map=jnp.zeros((S, V, H, W, 10))), b, loss_cfg().joint)
  with pytest.raises(ValueError, match="no field"):
    depth_loss(dict(depth=b["depth"]), b, loss_cfg().depth)
  cfg = loss_cfg()
  cfg.weights.posee = 1.0
  with pytest.raises(ValueError, match="posee"):
    compute_losses(perfect_preds(b), b, cfg)


def test_type_balance_weights_classes_equally():
  b = make_example()
  p = perfect_preds(b)
  # Uniform logits: CE = log 3 on every pixel, balanced or not.
  p["joint_map"] = p["joint_map"].at[..., 0:3].set(0.0)
  for bal in (False, True):
    cfg = loss_cfg().joint
    cfg.type_balance = bal
    np.testing.assert_allclose(joint_loss(p, b, cfg)["joint_type"], np.log(3.0), rtol=1e-5)
  # Perfect on static pixels, uniform elsewhere: the plain mean is diluted by the static pixels,
  # the balanced one is the mean over the classes present.
  jm = b["joint_map"]
  static = (jm[..., 0] > 0.5)[..., None]
  p["joint_map"] = (
    p["joint_map"]
    .at[..., 0:3]
    .set(jnp.where(static, jnp.where(jm[..., 0:3] > 0.5, 30.0, -30.0), 0.0))
  )
  fg, oh = np.asarray(b["mask"]), np.asarray(jm[..., 0:3]) > 0.5
  n = [(fg & oh[..., c]).sum() for c in range(3)]
  cfg = loss_cfg().joint
  plain = float(joint_loss(p, b, cfg)["joint_type"])
  np.testing.assert_allclose(plain, np.log(3.0) * (n[1] + n[2]) / sum(n), rtol=1e-4)
  cfg.type_balance = True
  bal = float(joint_loss(p, b, cfg)["joint_type"])
  present = [c for c in range(3) if n[c] > 0]
  np.testing.assert_allclose(
    bal, np.log(3.0) * len([c for c in present if c > 0]) / len(present), rtol=1e-4
  )
  # Jit/grad-safe and finite with an empty mask.
  b0 = dict(b, mask=jnp.zeros_like(b["mask"]))
  g = jax.grad(lambda jmp: joint_loss(dict(p, joint_map=jmp), b0, cfg)["joint_type"])(
    p["joint_map"]
  )
  assert np.all(np.isfinite(np.asarray(g)))
