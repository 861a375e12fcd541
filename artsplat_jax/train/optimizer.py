"""AdamW with per-group learning rates and exactly-frozen groups (paper Sec. 4.1).

Parameters are labelled by `model.param_groups` (one group name per leaf). A group is either
frozen or trained with AdamW at `lr_mult[group]` × the schedule (LoRA at 0.1×, paper). Freezing
uses `optax.partition` with `optax.set_to_zero()`: frozen leaves get update 0 and no optimizer
state. (`optax.masked` would pass their raw gradients through as updates, so it is never used.)
Frozen gradients are zeroed *before* the global-norm clip so they do not count towards it and
XLA can drop their computation.

Schedule: linear warm-up from 0 to `lr` over `warmup_steps`, cosine decay to `end_lr` at
`total_steps`.

Optional `ema_decay` > 0 (a from-scratch option of the tiny probes, off everywhere else): the
chain's last link keeps an exponential moving average of the parameters after each update
(`ema_params`); it passes the updates through unchanged, so training is the same with or without
it, and validation, export and warm starts read the average (`eval_params`). Batch-1 training at
a high learning rate jitters from step to step; the average is what a checkpoint should hold.
"""

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

FROZEN = "frozen"


def lr_schedule(cfg):
  """optax schedule from cfg.{lr, end_lr, warmup_steps, total_steps}."""
  if cfg.total_steps <= cfg.warmup_steps:
    raise ValueError(
      f"optim: total_steps {cfg.total_steps} must exceed warmup_steps {cfg.warmup_steps}"
    )
  return optax.warmup_cosine_decay_schedule(
    0.0, cfg.lr, cfg.warmup_steps, cfg.total_steps, cfg.end_lr
  )


def optimizer_labels(groups, trainable_groups, lr_mult, known_groups):
  """Map a pytree of group names to optimizer partition labels ('frozen' or 'lr_x<mult>').

  groups: pytree of str (model.param_groups); trainable_groups: iterable of group names;
  lr_mult: {group: float} (missing groups: 1.0); known_groups: every group the model defines.
  Raises ValueError for lr_mult entries naming an unknown group, so a misspelled group cannot
  silently train at 1× (a known group may be absent, e.g. LoRA at rank 0).
  """
  trainable = set(trainable_groups)
  unknown = set(lr_mult) - set(known_groups)
  if unknown:
    raise ValueError(
      f"optim.lr_mult names unknown groups {sorted(unknown)}; the model's groups "
      f"are {sorted(known_groups)}"
    )
  return jax.tree.map(
    lambda g: f"lr_x{float(lr_mult.get(g, 1.0))}" if g in trainable else FROZEN, groups
  )


class EmaState(NamedTuple):
  """count int32 [] updates averaged; ema: a parameter-shaped pytree (fp32 as the params)."""

  count: jnp.ndarray
  ema: Any


def ema_params(decay: float) -> optax.GradientTransformation:
  """EMA of params + updates, with the usual warm-up decay min(decay, (1 + n) / (10 + n)) so the
  first steps do not average in the initialisation. Updates pass through unchanged."""
  if not 0.0 < decay < 1.0:
    raise ValueError(f"optim.ema_decay must be in (0, 1), got {decay}")

  def init(params):
    return EmaState(jnp.zeros((), jnp.int32), jax.tree.map(jnp.asarray, params))

  def update(updates, state, params=None):
    if params is None:
      raise ValueError("ema_params needs params (tx.update(grads, state, params))")
    n = state.count.astype(jnp.float32)
    d = jnp.minimum(decay, (1.0 + n) / (10.0 + n))
    ema = jax.tree.map(
      lambda e, p, u: (d * e + (1.0 - d) * (p + u)).astype(e.dtype), state.ema, params, updates
    )
    return updates, EmaState(state.count + 1, ema)

  return optax.GradientTransformation(init, update)


def find_ema(opt_state):
  """The EmaState inside an optimizer state from `make_optimizer`, or None."""
  for s in jax.tree.leaves(opt_state, is_leaf=lambda x: isinstance(x, EmaState)):
    if isinstance(s, EmaState):
      return s
  return None


def eval_params(params, opt_state):
  """The parameters to evaluate / export: the EMA when the optimizer keeps one, else params."""
  s = find_ema(opt_state)
  return params if s is None else s.ema


def make_optimizer(cfg, labels):
  """The full gradient transformation for a labels pytree from `optimizer_labels`.

  cfg: optim ConfigDict (lr, end_lr, warmup_steps, total_steps, b1, b2, weight_decay, clip_norm,
  mu_dtype, optional ema_decay). Returns optax.GradientTransformation.
  """
  sched = lr_schedule(cfg)
  names = sorted(set(jax.tree.leaves(labels)))
  mu_dtype = None if cfg.get("mu_dtype") in (None, "", "float32") else cfg.mu_dtype
  transforms = {}
  for name in names:
    if name == FROZEN:
      transforms[name] = optax.set_to_zero()
    else:
      mult = float(name[len("lr_x") :])
      transforms[name] = optax.adamw(
        lambda step, m=mult: m * sched(step),
        b1=cfg.b1,
        b2=cfg.b2,
        weight_decay=cfg.weight_decay,
        mu_dtype=mu_dtype,
      )
  zero_frozen = optax.partition(
    {n: (optax.set_to_zero() if n == FROZEN else optax.identity()) for n in names}, labels
  )
  links = [
    zero_frozen,
    optax.clip_by_global_norm(cfg.clip_norm),
    optax.partition(transforms, labels),
  ]
  if cfg.get("ema_decay", 0.0):
    links.append(ema_params(float(cfg.ema_decay)))
  return optax.chain(*links)
