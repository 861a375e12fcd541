"""Shared by tests/test_train_*.py: the smoke config and a direct (non-CLI) step runner."""

import pathlib

from configs import smoke  # configs/ is installed with the project (pyproject packages)

ROOT = pathlib.Path(__file__).resolve().parents[2]  # the repository root


def smoke_config(**overrides):
  c = smoke.get_config()
  c.train.eval_every = 0
  for k, v in overrides.items():
    node = c
    *path, last = k.split(".")
    for p in path:
      node = node[p]
    node[last] = v
  return c


def run_steps(config, mesh, n, *, start_batch=0):
  """Build on `mesh`, run n steps on the synthetic train stream; -> (setup, state, [metrics]).

  The step donates its input state, so `setup.state` is consumed; `setup.initial_params` keeps
  a host copy of the parameters before the first step.
  """
  import jax

  from artsplat_jax.train import data as data_lib
  from artsplat_jax.train import loop

  setup = loop.build(config, mesh)
  it = data_lib.make_iterator(config.data, "train", process_index=0, process_count=1)
  for _ in range(start_batch):
    next(it)
  setup.initial_params = jax.device_get(setup.state.params)
  state, out = setup.state, []
  for _ in range(n):
    batch = jax.tree.map(lambda x: jax.device_put(x, setup.batch_sharding), next(it))
    state, m = setup.step_fn(state, batch, None)
    out.append(jax.device_get(m))
  return setup, state, out
