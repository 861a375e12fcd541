"""Validation step: loss terms plus interpretable joint and appearance errors on a batch.

Per-pixel metrics over the GT pixel sets of each example, averaged over the examples that have
pixels in that set (an example with no revolute pixel, say, does not count toward pivot_err and
theta_err: it is left out of their mean, not counted as 0):
  type_acc      argmax of the type logits equals the GT type (foreground)
  type_recall_revolute / type_recall_prismatic
                the same over the GT revolute / prismatic pixels only (type_acc is mostly the
                static pixels; these show a model that gives a whole object one joint type)
  axis_err_deg  sign-invariant angle between predicted and GT axis (moving pixels)
  pivot_err     d_perp of the predicted pivot from the GT axis line (revolute pixels)
  theta_err_deg |θ − θ*| in degrees (revolute); d_err |d − d*| (prismatic, normalized units)
  depth_absrel  |D̂ − D| / D (foreground)
Camera metrics over the frames other than frame 0 (which defines the frame):
  rot_err_deg           geodesic angle between predicted and GT camera rotations
  rot_err_identity_deg  the same for the guess "every camera is camera 0" (the constant the
                        camera head collapses to when it learns nothing): the bar to beat
  centre_err            distance of predicted from GT camera centres (normalized units)
  psnr          of the stage-2 renders vs the input images (only when the rgb loss is on)
  psnr_target   the same at the held-out views (when the batch has them:
                data.num_target_views > 0): novel-view PSNR, which input-view PSNR can hide
"""

import jax
import jax.numpy as jnp

from artsplat_jax import geometry as geo
from artsplat_jax import model as model_lib
from artsplat_jax.geometry.joints import JM_AXIS, JM_D, JM_PIVOT, JM_THETA, JM_TYPE, JointType
from artsplat_jax.losses import compute_losses, render_states
from artsplat_jax.losses._masked import masked_mean


def joint_metrics(preds, batch):
  """Interpretable per-pixel errors of one example (see module docstring).

  -> (values, weights): dicts of [] with the same keys; a weight is 1 when the example has a
  pixel in the metric's set, else 0 (its value is then 0 and the means leave it out).
  """
  jm, gt, fg = preds.joint_map.astype(jnp.float32), batch["joint_map"], batch["mask"]
  rev = fg & (gt[..., JM_TYPE][..., JointType.REVOLUTE] > 0.5)
  pri = fg & (gt[..., JM_TYPE][..., JointType.PRISMATIC] > 0.5)
  pred_type = jnp.argmax(jm[..., JM_TYPE], -1)
  acc = (pred_type == jnp.argmax(gt[..., JM_TYPE], -1)).astype(jnp.float32)
  terms = dict(
    type_acc=(acc, fg),
    type_recall_revolute=((pred_type == JointType.REVOLUTE).astype(jnp.float32), rev),
    type_recall_prismatic=((pred_type == JointType.PRISMATIC).astype(jnp.float32), pri),
    axis_err_deg=(geo.axis_angle_error_deg(jm[..., JM_AXIS], gt[..., JM_AXIS]), rev | pri),
    pivot_err=(
      geo.perpendicular_distance(jm[..., JM_PIVOT], gt[..., JM_PIVOT], gt[..., JM_AXIS]),
      rev,
    ),
    theta_err_deg=(jnp.degrees(jnp.abs(jm[..., JM_THETA] - gt[..., JM_THETA])), rev),
    d_err=(jnp.abs(jm[..., JM_D] - gt[..., JM_D]), pri),
    depth_absrel=(jnp.abs(preds.depth - batch["depth"]) / jnp.maximum(batch["depth"], 1e-6), fg),
  )
  values = {k: masked_mean(v, m) for k, (v, m) in terms.items()}
  weights = {k: jnp.any(m).astype(jnp.float32) for k, (_, m) in terms.items()}
  return values, weights


def camera_metrics(preds, batch):
  """Rotation / centre errors of the predicted cameras of frames 1..N-1 (module docstring)."""
  pe = preds.extrinsics.astype(jnp.float32).reshape((-1, 3, 4))[1:]
  ge = batch["extrinsics"].reshape((-1, 3, 4))[1:]
  eye = jnp.broadcast_to(jnp.eye(3, dtype=jnp.float32), ge[..., :3].shape)
  return dict(
    rot_err_deg=jnp.mean(jnp.degrees(geo.rotation_angle(pe[..., :3], ge[..., :3]))),
    rot_err_identity_deg=jnp.mean(jnp.degrees(geo.rotation_angle(eye, ge[..., :3]))),
    centre_err=jnp.mean(jnp.linalg.norm(geo.camera_centers(pe) - geo.camera_centers(ge), axis=-1)),
  )


def _psnr(mse):
  """PSNR (dB) of images in [0, 1] from their mean squared error (floored at 1e-10)."""
  return -10.0 * jnp.log10(jnp.maximum(mse, 1e-10))


def make_eval_step(
  graphdef, loss_cfg, batch_sharding, const_sharding, metric_sharding, *, params_sharding
):
  """jit of f(params, batch, lpips_params) -> (sums, counts): per metric the sum of its
  per-example values over the batch's examples that count for it, and how many did
  (`mean_metrics` turns the sums of several batches into means)."""

  def one(params, batch, lpips_params):
    preds = model_lib.apply(graphdef, params, batch["images"])
    out = dict(compute_losses(preds, batch, loss_cfg, lpips_params))
    joint, weights = joint_metrics(preds, batch)
    out.update(joint)
    out.update(camera_metrics(preds, batch))
    if loss_cfg.weights.rgb > 0:
      # the rendering loss has rendered the input views (and, with target_weight > 0, the
      # held-out ones) already: its MSEs are the PSNRs' (the rasterizer is not rerun)
      out["psnr"] = _psnr(out["rgb_mse"])
      if "target_images" in batch:  # held-out views (data.num_target_views): novel-view PSNR
        t_mse = out.get("rgb_target_mse")
        if t_mse is None:  # held-out views in the batch but not in the loss (weight 0)
          shown, _ = render_states(preds, batch, loss_cfg.rgb, targets=True)
          t_mse = jnp.mean((shown - batch["target_images"]) ** 2)
        out["psnr_target"] = _psnr(t_mse)
    weights = {k: weights.get(k, jnp.float32(1.0)) for k in out}  # the rest: every example
    return out, weights

  def step(params, batch, lpips_params):
    out, weights = jax.vmap(lambda b: one(params, b, lpips_params))(batch)
    sums = {k: jnp.sum(v * weights[k]) for k, v in out.items()}
    return sums, jax.tree.map(jnp.sum, weights)

  return jax.jit(
    step,
    in_shardings=(params_sharding, batch_sharding, const_sharding),
    out_shardings=metric_sharding,
  )


def mean_metrics(batches):
  """Means over the examples of several eval-step results [(sums, counts), ...] -> dict.

  A metric no example counted for (no prismatic pixel in any batch, say) is left out.
  """
  sums, counts = {}, {}
  for s, c in batches:
    for k in s:
      sums[k] = sums.get(k, 0.0) + float(s[k])
      counts[k] = counts.get(k, 0.0) + float(c[k])
  return {k: sums[k] / counts[k] for k in sums if counts[k] > 0}
