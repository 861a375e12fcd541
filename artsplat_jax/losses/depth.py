"""L_depth: VGGT's confidence-weighted depth loss (`training/loss.py`, `regression_loss`).

With e = |D̂ − D| (the channel norm of a 1-channel residual, i.e. not squared although VGGT's
docstring says squared) and c the predicted confidence, over valid GT pixels:
  L_conf = mean(γ e c − α log c)        γ = 1, α = 0.2, quantile-filtered
  L_reg  = mean(e)                       quantile-filtered (VGGT adds it to the total too)
  L_grad = multi-scale gradient matching (4 scales, stride 2^k), not confidence-weighted
  L_depth = L_conf + L_reg + L_grad;  the paper's λ_d = 3 multiplies it outside.
Quantile filter (`filter_by_quantile`, valid_range 0.98): see `quantile_filtered_mean`.

Where this differs from the VGGT paper's formula (Σ|Σ⊙(D̂−D)| + |Σ⊙(∇D̂−∇D)| − α log Σ): the
gradient term is unweighted, a plain regression term is added and outliers are filtered, all as
in the released code. Difference from the code: filtering and means are per example (the trainer
averages examples), VGGT's are over the whole batch; VGGT's random subsampling above 1e8
elements never triggers at our sizes and is not implemented.
"""

import jax.numpy as jnp

from artsplat_jax.losses._masked import confidence_regression, field


def gradient_loss(pred, gt, mask, n_scales=4, hard_max=100.0):
  """VGGT's multi-scale "grad" loss on depth maps.

  pred, gt: [N, H, W]; mask: [N, H, W] bool. At scale k the maps are subsampled with stride 2^k;
  d = mask (pred − gt); |d[x+1] − d[x]| in x and y, kept where both neighbours are valid, clamped
  to <= hard_max, summed and divided by the number of valid pixels at that scale (0 if none).
  Returns the mean over scales. -> [].
  """
  total = 0.0
  for k in range(n_scales):
    s = 2**k
    p, g = pred[:, ::s, ::s], gt[:, ::s, ::s]
    m = mask[:, ::s, ::s].astype(pred.dtype)
    d = m * (p - g)
    gx = jnp.minimum(jnp.abs(d[:, :, 1:] - d[:, :, :-1]) * (m[:, :, 1:] * m[:, :, :-1]), hard_max)
    gy = jnp.minimum(jnp.abs(d[:, 1:, :] - d[:, :-1, :]) * (m[:, 1:, :] * m[:, :-1, :]), hard_max)
    count = jnp.sum(m)
    total = total + jnp.where(count > 0, (jnp.sum(gx) + jnp.sum(gy)) / jnp.maximum(count, 1.0), 0.0)
  return total / n_scales


def depth_loss(preds, batch, cfg):
  """Depth loss of one example.

  Args:
    preds: `depth` [S, V, H, W] (normalized units), `depth_conf` [S, V, H, W] (> 0; VGGT's
      1 + exp activation makes it >= 1).
    batch: `depth` [S, V, H, W] (normalized camera z, 0 on bg), `mask` [S, V, H, W] bool.
    cfg: `gamma`, `alpha`, `quantile`, `min_elements`, `grad_scales`.

  Returns:
    dict: depth_conf, depth_reg, depth_grad, depth (their sum).
  """
  pred = field(preds, "depth").astype(jnp.float32)
  conf = field(preds, "depth_conf").astype(jnp.float32)
  gt, mask = batch["depth"], batch["mask"]
  if pred.shape != gt.shape or conf.shape != gt.shape or mask.shape != gt.shape:
    raise ValueError(
      f"depth_loss: shapes pred {pred.shape} conf {conf.shape} gt {gt.shape} "
      f"mask {mask.shape} must agree ([S,V,H,W])"
    )
  h, w = gt.shape[-2:]
  pred, conf, gt, mask = (x.reshape(-1, h, w) for x in (pred, conf, gt, mask))
  c, r = confidence_regression(jnp.abs(gt - pred), conf, mask, cfg)
  out = dict(
    depth_conf=c, depth_reg=r, depth_grad=gradient_loss(pred, gt, mask, n_scales=cfg.grad_scales)
  )
  out["depth"] = out["depth_conf"] + out["depth_reg"] + out["depth_grad"]
  return out
