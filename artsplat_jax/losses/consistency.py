"""L_consist (paper Eqs. 6–7): per-part means of the invariant channels agree across states.

  μ_p^(s) = mean over Ω_p^(s) of J_inv (channels 0–8: type logits, axis, pivot)
  L_consist = 1/|P| Σ_{p∈P} ‖μ_p^(0) − μ_p^(1)‖₂

P = moving parts (GT part index k >= 1 with a non-static joint) seen in both states. For S > 2
states we average over all state pairs (s < s'); for S = 2 this is exactly the paper.
Ω_p^(s) collects the foreground pixels with GT part label p over all V views of state s.
"""

import jax.numpy as jnp

from artsplat_jax.geometry import safe_norm
from artsplat_jax.geometry.joints import JM_INVARIANT, JointType
from artsplat_jax.geometry.parts import part_means  # noqa: F401 (also re-exported by losses)
from artsplat_jax.losses._masked import field


def consistency_loss(preds, batch, cfg):
  """Cross-state consistency of one example.

  Args:
    preds: `joint_map` [S, V, H, W, 11].
    batch: `part` [S, V, H, W] int32 (-1 bg, 0 base, k >= 1 part k), `mask` [S, V, H, W],
      `joint_type` [K] int32 (row 0 base = 0), `part_valid` [K] bool.
    cfg: unused (kept for the common loss signature).

  Returns:
    dict: consist.
  """
  del cfg
  jinv = field(preds, "joint_map")[..., JM_INVARIANT].astype(jnp.float32)
  jt, pv = batch["joint_type"], batch["part_valid"]
  k = jt.shape[-1]
  means, counts = part_means(jinv, batch["part"], batch["mask"], k)
  moving = pv & (jt != JointType.STATIC)
  n_states = means.shape[0]
  total, n = 0.0, 0.0
  for s in range(n_states):
    for t in range(s + 1, n_states):
      ok = (moving & (counts[s] > 0) & (counts[t] > 0)).astype(jnp.float32)
      total = total + jnp.sum(ok * safe_norm(means[s] - means[t]))
      n = n + jnp.sum(ok)
  return dict(consist=total / jnp.maximum(n, 1.0))
