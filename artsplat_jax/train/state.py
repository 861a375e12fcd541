"""The train state: a plain pytree (no framework object), checkpointed as a whole.

step        int32 []  batches consumed (skipped non-finite updates included)
params      model parameters (nnx.State pytree from `model.init`)
opt_state   optax state (frozen groups have none)
rng         uint32 [2] raw PRNG key, PRNGKey(seed). Carried and checkpointed only: the train step
            draws no randomness, so nothing reads or folds it today (it stays in the state so
            checkpoints keep their format; a stochastic step should use fold_in(rng, step)).
bad_streak  int32 []  consecutive skipped (non-finite) updates
skipped     int32 []  total skipped updates
"""

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from artsplat_jax.train import optimizer


@struct.dataclass
class TrainState:
  step: jnp.ndarray
  params: Any
  opt_state: Any
  rng: jnp.ndarray
  bad_streak: jnp.ndarray
  skipped: jnp.ndarray


def create(params, tx, seed: int) -> TrainState:
  """Fresh state around `params` (jit this with out_shardings to place it)."""
  return TrainState(
    step=jnp.zeros((), jnp.int32),
    params=params,
    opt_state=tx.init(params),
    rng=jax.random.PRNGKey(seed),
    bad_streak=jnp.zeros((), jnp.int32),
    skipped=jnp.zeros((), jnp.int32),
  )


def abstract(state):
  """ShapeDtypeStructs (with the arrays' shardings) of a concrete state: restore target."""
  return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding), state)


def eval_params(state: TrainState):
  """What validation, export and warm starts read: the parameters' EMA when the optimizer keeps
  one (`optim.ema_decay`), else the parameters."""
  return optimizer.eval_params(state.params, state.opt_state)
