"""The jitted train step: non-finite updates are skipped without touching the state; frozen
parameters stay bit-identical while LoRA and heads change; the step lowers with the expected
shardings. (8 simulated devices vs 1: tests/test_train_distributed.py.)"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers.train import run_steps, smoke_config

from artsplat_jax import model as model_lib
from artsplat_jax.train import sharding as sh

# Each test compiles the smoke model's train step (minutes on the shared 2-core box).
pytestmark = pytest.mark.slow


def bits(x):
  return np.asarray(x).view(np.uint32 if np.asarray(x).dtype == np.float32 else np.uint16)


def test_frozen_bit_identical_lora_and_heads_change():
  # Full-model-like setup at smoke size: LoRA on, backbone frozen.
  c = smoke_config()
  c.model.overrides.lora_rank = 4
  c.model.overrides.trainable_groups = ("lora", "state_tokens", "csa", "joint", "gaussian")
  mesh = sh.make_mesh(1, 1, devices=jax.devices()[:1])
  setup, state0, _ = run_steps(c, mesh, 0)
  p0 = jax.device_get(state0.params)
  _, state, ms = run_steps(c, mesh, 3)
  assert all(m["update_ok"] == 1.0 for m in ms)
  groups = model_lib.param_groups(p0, setup.model_cfg)
  flat0 = jax.tree.leaves(p0)
  flat1 = jax.tree.leaves(jax.device_get(state.params))
  changed = {}
  for g, a, b in zip(jax.tree.leaves(groups), flat0, flat1):
    same = np.array_equal(bits(a), bits(b))
    changed.setdefault(g, []).append(not same)
  for g in ("aggregator", "camera", "depth", "dino"):
    assert not any(changed[g]), f"frozen group {g} changed"
  for g in ("lora", "joint", "gaussian", "csa"):
    assert any(changed[g]), f"trainable group {g} did not change"


def test_nonfinite_batch_is_skipped_and_state_untouched():
  c = smoke_config()
  mesh = sh.make_mesh(1, 1, devices=jax.devices()[:1])
  from artsplat_jax.train import data as data_lib
  from artsplat_jax.train import loop

  setup = loop.build(c, mesh)
  it = data_lib.make_iterator(c.data, "train", process_index=0, process_count=1)
  good = next(it)
  bad = dict(
    good,
    images=np.where(
      np.arange(good["images"].size).reshape(good["images"].shape) % 97 == 0, np.nan, good["images"]
    ).astype(np.float32),
  )
  put = lambda b: jax.tree.map(lambda x: jax.device_put(x, setup.batch_sharding), b)
  before = jax.device_get(setup.state)
  state, m = setup.step_fn(setup.state, put(bad), None)
  m = jax.device_get(m)
  assert m["update_ok"] == 0.0 and m["bad_streak"] == 1 and m["skipped"] == 1
  after = jax.device_get(state)
  for a, b in zip(
    jax.tree.leaves((before.params, before.opt_state)),
    jax.tree.leaves((after.params, after.opt_state)),
  ):
    assert np.array_equal(np.asarray(a), np.asarray(b))
  assert int(after.step) == 1
  state, m = setup.step_fn(state, put(bad), None)
  assert int(m["bad_streak"]) == 2
  state, m = setup.step_fn(state, put(good), None)
  m = jax.device_get(m)
  assert m["update_ok"] == 1.0 and m["bad_streak"] == 0 and m["skipped"] == 2
  assert np.isfinite(m["total"]) and m["grad_norm"] > 0


def test_compiled_step_reports_memory_and_donates():
  c = smoke_config()
  mesh = sh.make_mesh(1, 1, devices=jax.devices()[:1])
  from artsplat_jax.train import loop

  setup = loop.build(c, mesh, abstract_only=True)
  # one synthetic example built eagerly (it is made with numpy through data.example), then only
  # its shapes and dtypes
  from artsplat_jax.train.synthetic import SyntheticSource

  batch = jax.tree.map(jnp.asarray, SyntheticSource(2, 2, 2, 56, 56)[0])
  batch = jax.tree.map(
    lambda x: jax.ShapeDtypeStruct((2,) + x.shape, x.dtype, sharding=setup.batch_sharding), batch
  )
  _, info = loop.compile_step(setup, batch)
  assert info["argument_size_in_bytes"] > 0 and info["flops"] > 0
  # The state is donated: its buffers are aliased to the outputs.
  assert info["alias_size_in_bytes"] > 0
