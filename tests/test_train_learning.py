"""Learning signal (slow): the tiny model's stage-1 loss falls clearly within a few hundred steps
on a small fixed set of procedural examples (fixed seed), every supervised term with it; stage-2
steps (rendering loss through the GT-part articulation and the rasterizer) give finite, non-zero
gradients.

Why a fixed set of examples: with fresh states and views every step the canonical frame (camera
0) changes every time, and learning joint axes in it is the real, slow task (the tiny model needs
thousands of steps, see benchmarks/RESULTS.md); whether data -> model -> losses -> optimizer
learn at all is what a test can decide in minutes, and memorising a few examples decides it.
"""

import jax
import numpy as np
import pytest
from helpers.train import smoke_config

from artsplat_jax.train import data as data_lib
from artsplat_jax.train import loop
from artsplat_jax.train import sharding as sh

pytestmark = pytest.mark.slow


def procedural_config(steps):
  c = smoke_config()
  c.data.kind = "procedural"
  c.data.batch_size = 1
  c.data.views = 2
  c.data.num_examples = 16  # a small fixed dataset, revisited
  c.data.num_threads = 1
  c.total_steps = steps
  c.optim.warmup_steps = 20
  c.optim.lr = 1e-3
  c.optim.end_lr = 1e-4
  return c


def run(c, n, lpips_params=None, fixed=0):
  """n steps; with fixed > 0 the first `fixed` batches of the stream are cycled."""
  mesh = sh.make_mesh(1, 1, devices=jax.devices()[:1])
  setup = loop.build(c, mesh, lpips_params=lpips_params)
  it = data_lib.make_iterator(c.data, "train", process_index=0, process_count=1)
  pool = [next(it) for _ in range(fixed)]
  state, ms = setup.state, []
  for i in range(n):
    host = pool[i % fixed] if fixed else next(it)
    b = jax.tree.map(lambda x: jax.device_put(x, setup.batch_sharding), host)
    state, m = setup.step_fn(state, b, lpips_params)
    ms.append(jax.device_get(m))
  return ms


def test_stage1_loss_falls():
  n, k = 200, 20
  c = procedural_config(n)
  c.model.overrides = dict(img_size=56)  # the tiny model itself (width 128, 4 layers) at 56²
  ms = run(c, n, fixed=4)
  assert all(m["update_ok"] == 1 for m in ms)
  for term, factor in (("total", 0.5), ("pose", 0.7), ("depth", 0.7), ("joint", 0.5)):
    v = np.array([m[term] for m in ms])
    assert np.all(np.isfinite(v)), term
    first, last = v[:k].mean(), v[-k:].mean()
    print(f"stage-1 {term}: first-{k} mean {first:.3f} -> last-{k} mean {last:.3f}")
    assert last < factor * first, (term, first, last)


def test_stage2_steps_finite_gradients_through_rasterizer():
  c = procedural_config(4)
  c.optim.warmup_steps = 1
  c.loss.weights.rgb = 1.0
  c.loss.rgb.lpips_weight = 0.0  # LPIPS itself is tested in test_losses_lpips.py
  ms = run(c, 3)
  for m in ms:
    assert m["update_ok"] == 1.0 and np.isfinite(m["rgb"]) and m["rgb"] > 0
    assert np.isfinite(m["grad_norm"]) and m["grad_norm"] > 0
