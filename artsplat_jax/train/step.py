"""One training step, `train_step(state, batch) -> (state, metrics)`, jitted once.

The step is the same for both stages: which parameters train is in the optimizer's labels and
whether the rendering loss is on is `loss.weights.rgb` (config, not code). The batch holds B
objects (leading dim, sharded over data × fsdp); the model and the losses are vmapped over
them and the loss is the mean over objects.

Robustness: when the loss or the (trainable) gradient norm is not finite, the update is
skipped: params and optimizer state are passed through unchanged (`jnp.where` per leaf),
`bad_streak`/`skipped` count it and `step` still advances (the batch was consumed).
"""

import functools

import jax
import jax.numpy as jnp
import optax

from artsplat_jax import model as model_lib
from artsplat_jax.losses import compute_losses
from artsplat_jax.train.optimizer import FROZEN
from artsplat_jax.train.state import TrainState


def trainable_norm(grads, labels):
  """Global ℓ2 norm over the trainable leaves only (frozen gradients never get computed)."""
  sq = [
    jnp.sum(jnp.square(g.astype(jnp.float32)))
    for g, lbl in zip(jax.tree.leaves(grads), jax.tree.leaves(labels))
    if lbl != FROZEN
  ]
  return jnp.sqrt(sum(sq)) if sq else jnp.zeros((), jnp.float32)


def loss_fn(params, batch, graphdef, loss_cfg, lpips_params):
  """Mean loss over the B objects of `batch` and the mean of every named term."""
  preds = jax.vmap(lambda im: model_lib.apply(graphdef, params, im))(batch["images"])
  terms = jax.vmap(lambda p, b: compute_losses(p, b, loss_cfg, lpips_params))(preds, batch)
  terms = jax.tree.map(jnp.mean, terms)
  return terms["total"], terms


def train_step(state: TrainState, batch, lpips_params, *, graphdef, loss_cfg, tx, labels, schedule):
  """Unjitted step body; see `make_train_step`."""
  (loss, terms), grads = jax.value_and_grad(loss_fn, has_aux=True)(
    state.params, batch, graphdef, loss_cfg, lpips_params
  )
  gnorm = trainable_norm(grads, labels)
  ok = jnp.isfinite(loss) & jnp.isfinite(gnorm)
  updates, opt_state = tx.update(grads, state.opt_state, state.params)
  params = optax.apply_updates(state.params, updates)
  keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(ok, n, o), new, old)
  new = state.replace(
    step=state.step + 1,
    params=keep(params, state.params),
    opt_state=keep(opt_state, state.opt_state),
    bad_streak=jnp.where(ok, 0, state.bad_streak + 1),
    skipped=state.skipped + jnp.where(ok, 0, 1),
  )
  metrics = dict(
    terms,
    grad_norm=gnorm,
    update_ok=ok.astype(jnp.float32),
    lr=schedule(state.step - state.skipped),
    bad_streak=new.bad_streak,
    skipped=new.skipped,
  )
  return new, metrics


def make_train_step(
  graphdef,
  loss_cfg,
  tx,
  labels,
  schedule,
  state_shardings,
  batch_shardings,
  const_shardings,
  metric_sharding,
):
  """jax.jit of the step with explicit in/out shardings; the state is donated.

  Returns f(state, batch, lpips_params) -> (state, metrics). `lpips_params` (or None) is an
  argument rather than a closure so 58 MB of VGG weights are not baked into the program.
  """
  body = functools.partial(
    train_step, graphdef=graphdef, loss_cfg=loss_cfg, tx=tx, labels=labels, schedule=schedule
  )
  return jax.jit(
    body,
    in_shardings=(state_shardings, batch_shardings, const_shardings),
    out_shardings=(state_shardings, metric_sharding),
    donate_argnums=0,
  )
