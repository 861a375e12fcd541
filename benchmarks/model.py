"""Model benchmarks: tiny forward time, and compile-only memory of the full config.

  python benchmarks/model.py tiny          # jitted forward of ModelConfig.tiny() on 8 × 112²
  python benchmarks/model.py full-infer    # full config, 8 × 448², bf16 compute + bf16 weights
  python benchmarks/model.py full-train    # full config LoRA train step (AdamW), bf16, remat
  python benchmarks/model.py all

Memory numbers come from `jax.jit(f).lower(*ShapeDtypeStructs).compile().memory_analysis()`:
nothing is allocated, the reported peak is arguments + outputs + temporaries − aliased (donated)
buffers of the compiled program on the current backend.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402

from artsplat_jax.model import (ModelConfig, abstract_init, apply, init,  # noqa: E402
                                trainable_mask)

GB = 1024 ** 3


def _mem(compiled) -> dict:
  m = compiled.memory_analysis()
  arg, out = m.argument_size_in_bytes, m.output_size_in_bytes
  tmp, alias = m.temp_size_in_bytes, m.alias_size_in_bytes
  return dict(arguments_gb=arg / GB, outputs_gb=out / GB, temp_gb=tmp / GB, alias_gb=alias / GB,
              peak_gb=(arg + out + tmp - alias) / GB)


def bench_tiny(repeats: int = 10) -> dict:
  cfg = ModelConfig.tiny()
  graphdef, params = init(cfg, 0)
  x = jax.random.uniform(jax.random.key(0), (2, 4, 112, 112, 3))
  f = jax.jit(lambda p, im: apply(graphdef, p, im))
  t0 = time.perf_counter()
  jax.block_until_ready(f(params, x))
  compile_s = time.perf_counter() - t0
  times = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(f(params, x))
    times.append(time.perf_counter() - t0)
  n = sum(int(np.prod(v.shape)) for v in jax.tree.leaves(params))
  return dict(params=n, compile_plus_first_s=compile_s, median_s=float(np.median(times)),
              min_s=float(np.min(times)))


def _sds(tree, dtype=None):
  return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, dtype or s.dtype), tree)


def bench_full_infer(S=2, V=4, size=448) -> dict:
  """Inference: bf16 matmuls, bf16 weights (AnySplat stores its aggregator in bf16), fp32 heads."""
  cfg = ModelConfig.full(dtype="bfloat16")
  graphdef, shapes = abstract_init(cfg)
  params = _sds(shapes, jnp.bfloat16)
  x = jax.ShapeDtypeStruct((S, V, size, size, 3), jnp.float32)
  t0 = time.perf_counter()
  compiled = jax.jit(lambda p, im: apply(graphdef, p, im)).lower(params, x).compile()
  out = _mem(compiled)
  out["compile_s"] = time.perf_counter() - t0
  return out


def bench_full_train(S=2, V=4, size=448) -> dict:
  """One LoRA training step: fp32 params, bf16 compute, remat per block, AdamW on the trainable
  groups (LoRA, state tokens, CSA, joint head, Gaussian head); the frozen rest gets no grads."""
  cfg = ModelConfig.full(dtype="bfloat16", remat=True)
  graphdef, shapes = abstract_init(cfg)
  mask = trainable_mask(shapes, cfg)
  leaves, treedef = jax.tree.flatten(shapes)
  mflat = jax.tree.leaves(mask)
  train_idx = [i for i, m in enumerate(mflat) if m]
  frozen_idx = [i for i, m in enumerate(mflat) if not m]
  tx = optax.adamw(1e-4, b1=0.9, b2=0.95, weight_decay=0.05)

  def merge(train, frozen):
    full = [None] * len(leaves)
    for i, v in zip(train_idx, train):
      full[i] = v
    for i, v in zip(frozen_idx, frozen):
      full[i] = v
    return jax.tree.unflatten(treedef, full)

  def loss_fn(train, frozen, images):
    p = apply(graphdef, merge(train, frozen), images)
    # Touch every head so every trainable group receives gradient.
    return (jnp.mean(p.depth) + jnp.mean(p.pose_enc ** 2) + jnp.mean(p.joint_map ** 2)
            + jnp.mean(p.gaussians_raw ** 2) + jnp.mean(p.merge_conf))

  def step(train, opt_state, frozen, images):
    loss, g = jax.value_and_grad(loss_fn)(train, frozen, images)
    upd, opt_state = tx.update(g, opt_state, train)
    return optax.apply_updates(train, upd), opt_state, loss

  train = [jax.ShapeDtypeStruct(leaves[i].shape, jnp.float32) for i in train_idx]
  frozen = [jax.ShapeDtypeStruct(leaves[i].shape, jnp.float32) for i in frozen_idx]
  opt_state = jax.eval_shape(tx.init, train)
  x = jax.ShapeDtypeStruct((S, V, size, size, 3), jnp.float32)
  t0 = time.perf_counter()
  compiled = jax.jit(step, donate_argnums=(0, 1)).lower(train, opt_state, frozen, x).compile()
  out = _mem(compiled)
  out["compile_s"] = time.perf_counter() - t0
  out["trainable_params"] = sum(int(np.prod(t.shape)) for t in train)
  out["frozen_params"] = sum(int(np.prod(t.shape)) for t in frozen)
  return out


def main(argv=None):
  ap = argparse.ArgumentParser()
  ap.add_argument("what", choices=["tiny", "full-infer", "full-train", "all"])
  args = ap.parse_args(argv)
  print(f"backend={jax.default_backend()} devices={jax.devices()} cpus={os.cpu_count()} "
        f"python={platform.python_version()} jax={jax.__version__}")
  todo = ["tiny", "full-infer", "full-train"] if args.what == "all" else [args.what]
  for w in todo:
    fn = {"tiny": bench_tiny, "full-infer": bench_full_infer, "full-train": bench_full_train}[w]
    res = fn()
    print(w, {k: (round(v, 3) if isinstance(v, float) else v) for k, v in res.items()}, flush=True)


if __name__ == "__main__":
  main()
