"""Learning signal (slow): on procedural objects rendered on the fly with a fixed seed, stage-1
loss falls clearly within a few hundred steps of a reduced tiny model; stage-2 steps (rendering
loss through the GT-part articulation and the rasterizer) give finite, non-zero gradients."""

import jax
import numpy as np
import pytest

from artsplat_jax.train import data as data_lib
from artsplat_jax.train import loop
from artsplat_jax.train import sharding as sh
from train_helpers import smoke_config

pytestmark = pytest.mark.slow


def procedural_config(steps):
  c = smoke_config()
  c.data.kind = "procedural"
  c.data.batch_size = 1
  c.data.views = 2
  c.data.num_examples = 16            # a small fixed dataset, revisited
  c.data.num_threads = 1
  c.total_steps = steps
  c.optim.warmup_steps = 20
  c.optim.lr = 1e-3
  c.optim.end_lr = 1e-4
  return c


def run(c, n, lpips_params=None):
  mesh = sh.make_mesh(1, 1, devices=jax.devices()[:1])
  setup = loop.build(c, mesh, lpips_params=lpips_params)
  it = data_lib.make_iterator(c.data, "train", process_index=0, process_count=1)
  state, ms = setup.state, []
  for _ in range(n):
    b = jax.tree.map(lambda x: jax.device_put(x, setup.batch_sharding), next(it))
    state, m = setup.step_fn(state, b, lpips_params)
    ms.append(jax.device_get(m))
  return ms


def test_stage1_loss_falls():
  n = 240
  ms = run(procedural_config(n), n)
  tot = np.array([m["total"] for m in ms])
  assert np.all(np.isfinite(tot)) and all(m["update_ok"] == 1 for m in ms)
  first, last = tot[:30].mean(), tot[-30:].mean()
  print(f"stage-1 loss first-30 mean {first:.3f} -> last-30 mean {last:.3f}")
  assert last < 0.6 * first, (first, last)


def test_stage2_steps_finite_gradients_through_rasterizer():
  c = procedural_config(4)
  c.optim.warmup_steps = 1
  c.loss.weights.rgb = 1.0
  c.loss.rgb.lpips_weight = 0.0       # LPIPS itself is tested in test_losses_lpips.py
  ms = run(c, 3)
  for m in ms:
    assert m["update_ok"] == 1.0 and np.isfinite(m["rgb"]) and m["rgb"] > 0
    assert np.isfinite(m["grad_norm"]) and m["grad_norm"] > 0
