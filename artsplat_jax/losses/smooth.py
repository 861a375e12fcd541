"""L_smooth: part-aware total variation of the joint map.

ℓ1 differences (summed over the chosen channels) between horizontally and vertically adjacent
pixels of the same frame that are both foreground and carry the same GT part label, averaged
over those pairs; differences across part boundaries are not penalized. All 11 channels are
piecewise constant per part and frame in the GT, so by default all are smoothed.
"""

import jax.numpy as jnp

from artsplat_jax.losses._masked import field


def smooth_loss(preds, batch, cfg):
  """Part-aware TV of one example.

  Args:
    preds: `joint_map` [S, V, H, W, 11].
    batch: `part` [S, V, H, W] int32, `mask` [S, V, H, W] bool.
    cfg: `channels` (sequence of joint-map channel indices, or None for all).

  Returns:
    dict: smooth.
  """
  j = field(preds, "joint_map").astype(jnp.float32)
  if cfg.get("channels") is not None:
    j = j[..., jnp.asarray(tuple(cfg.channels))]
  part = jnp.where(batch["mask"], batch["part"], -1)

  def pairs(a, b, pa, pb):
    same = ((pa == pb) & (pa >= 0)).astype(jnp.float32)
    return jnp.sum(same * jnp.sum(jnp.abs(a - b), axis=-1)), jnp.sum(same)

  sx, nx = pairs(j[..., :, 1:, :], j[..., :, :-1, :], part[..., :, 1:], part[..., :, :-1])
  sy, ny = pairs(j[..., 1:, :, :], j[..., :-1, :, :], part[..., 1:, :], part[..., :-1, :])
  return dict(smooth=(sx + sy) / jnp.maximum(nx + ny, 1.0))
