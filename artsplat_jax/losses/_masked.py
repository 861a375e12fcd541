"""Static-shape masked reductions shared by the losses.

Every reduction takes a boolean (or 0/1 float) mask of the values' shape and returns 0, never
NaN, when the mask is empty: losses must be jit-able with static shapes (no boolean indexing)
and an object with no revolute pixels, say, simply contributes nothing to that term.
"""

import jax
import jax.numpy as jnp


def field(tree, name):
  """`tree[name]` for mappings, `tree.name` otherwise (Predictions dataclass or a dict)."""
  if isinstance(tree, dict) or hasattr(tree, "keys"):
    try:
      return tree[name]
    except KeyError:
      raise ValueError(f"losses: input has no field {name!r}; has {sorted(tree.keys())}") from None
  if not hasattr(tree, name):
    raise ValueError(f"losses: {type(tree).__name__} has no field {name!r}")
  return getattr(tree, name)


def masked_mean(values, mask):
  """Mean of `values` over `mask` (same shape, or broadcastable). 0 for an empty mask. -> []."""
  m = jnp.broadcast_to(mask, values.shape).astype(values.dtype)
  return jnp.sum(values * m) / jnp.maximum(jnp.sum(m), 1.0)


def zero_nonfinite(x, hard_max=100.0):
  """VGGT's `check_and_fix_inf_nan`: non-finite -> 0, then clamp to [-hard_max, hard_max]."""
  x = jnp.where(jnp.isfinite(x), x, 0.0)
  return jnp.clip(x, -hard_max, hard_max)


def quantile_filtered_mean(values, mask, quantile=0.98, min_elements=1000, hard_max=100.0):
  """VGGT's `filter_by_quantile` followed by a mean, with static shapes.

  values, mask: [...] (flattened inside). With more than `min_elements` valid entries the
  values are clamped to `hard_max` and those >= min(q-quantile, hard_max) are dropped, unless
  that would leave `min_elements` or fewer. The quantile is the nearest-rank one,
  sorted_valid[round(q (n - 1))] (torch.quantile's "nearest"), computed on stop-gradient values.
  Returns the mean over what is kept (0 for an empty mask). -> [].
  """
  v = values.reshape(-1)
  m = jnp.broadcast_to(mask, values.shape).reshape(-1).astype(bool)
  n = jnp.sum(m)
  big = n > min_elements
  v = jnp.where(big, jnp.minimum(v, hard_max), v)
  # Invalid entries sort last, so the first n sorted entries are exactly the valid ones.
  srt = jnp.sort(jnp.where(m, jax.lax.stop_gradient(v), jnp.inf))
  idx = jnp.clip(jnp.round(quantile * (n - 1)).astype(jnp.int32), 0, v.shape[0] - 1)
  thresh = jnp.minimum(srt[idx], hard_max)
  keep = m & (v < thresh)
  use = big & (jnp.sum(keep) > min_elements)
  final = jnp.where(use, keep, m)
  return masked_mean(v, final)


def confidence_regression(err, conf, mask, cfg):
  """VGGT's confidence-weighted regression terms of residual norms err [...] with predicted
  confidence conf [...] > 0 over mask: (mean(γ e c − α log c), mean(e)), both quantile-filtered
  (`quantile_filtered_mean` with cfg.quantile / cfg.min_elements). -> ([], [])."""
  # log is guarded so a (wrongly) non-positive confidence gives a large finite loss, not NaN.
  conf_term = cfg.gamma * err * conf - cfg.alpha * jnp.log(jnp.maximum(conf, 1e-6))
  kw = dict(quantile=cfg.quantile, min_elements=cfg.min_elements)
  return (
    quantile_filtered_mean(zero_nonfinite(conf_term), mask, **kw),
    quantile_filtered_mean(zero_nonfinite(err), mask, **kw),
  )


def huber(x, delta=1.0):
  """Huber loss of residuals x [...]: x²/2 for |x| <= delta, delta (|x| − delta/2) beyond."""
  ax = jnp.abs(x)
  quad = jnp.minimum(ax, delta)
  return 0.5 * quad * quad + delta * (ax - quad)
