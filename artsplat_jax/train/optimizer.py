"""AdamW with per-group learning rates and exactly-frozen groups (paper Sec. 4.1).

Parameters are labelled by `model.param_groups` (one group name per leaf). A group is either
frozen or trained with AdamW at `lr_mult[group]` × the schedule (LoRA at 0.1×, paper). Freezing
uses `optax.partition` with `optax.set_to_zero()`: frozen leaves get update 0 and no optimizer
state. (`optax.masked` would pass their raw gradients through as updates, so it is never used.)
Frozen gradients are zeroed *before* the global-norm clip so they do not count towards it and
XLA can drop their computation.

Schedule: linear warm-up from 0 to `lr` over `warmup_steps`, cosine decay to `end_lr` at
`total_steps`.
"""

import jax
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


def make_optimizer(cfg, labels):
  """The full gradient transformation for a labels pytree from `optimizer_labels`.

  cfg: optim ConfigDict (lr, end_lr, warmup_steps, total_steps, b1, b2, weight_decay, clip_norm,
  mu_dtype). Returns optax.GradientTransformation.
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
  return optax.chain(
    zero_frozen, optax.clip_by_global_norm(cfg.clip_norm), optax.partition(transforms, labels)
  )
