"""Training benchmarks (numbers go to benchmarks/RESULTS.md, section "Training").

  # tiny config train-step time, stage 1 and stage 2 (synthetic data: the step alone)
  JAX_PLATFORMS=cpu python benchmarks/train.py step --stage 1 --steps 5
  JAX_PLATFORMS=cpu python benchmarks/train.py step --stage 2 --steps 3
  # a learning probe's step (configs/tiny_probe.py modifications), e.g. the 56² pose stage
  JAX_PLATFORMS=cpu python benchmarks/train.py step --probe half+points+pose_first --steps 5
  # any experiment config of configs/ as MODULE:ARG, e.g. the long run's render stage
  JAX_PLATFORMS=cpu python benchmarks/train.py step --config tiny_long:render --steps 3
  # full config: compile-only per-device memory of the train step on 8 simulated devices
  XLA_FLAGS=--xla_force_host_platform_device_count=8 JAX_PLATFORMS=cpu \
      python benchmarks/train.py memory --stage 1 --data 1 --fsdp 8 --batch 8

`step` reports compile time and the median wall time of `--steps` steady-state steps after
one warm-up step. `memory` lowers and compiles the step on abstract (never allocated) state
and batch, and prints XLA's per-device memory analysis and FLOPs.
"""

import argparse
import json
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def tiny_config(stage, probe=None, config=None):
  """The step's config: tiny stage `stage`, a tiny_probe argument `probe`, or `config`
  "MODULE:ARG" or "configs/MODULE.py:ARG" (`config_spec.load_config`); probes and configs on
  synthetic data at their own frame size."""
  from artsplat_jax.train.config_spec import load_config
  from configs import tiny_probe, tiny_stage1, tiny_stage2

  if probe is not None or config is not None:
    if config is not None:
      c = load_config(config)
    else:
      c = tiny_probe.get_config(probe)
    c.data.kind = "synthetic"  # the step alone, at the probe's size (data.height)
    c.data.view_curriculum = c.data.max_joints = None
    c.data.downsample = 1
  else:
    c = (tiny_stage1 if stage == 1 else tiny_stage2).get_config("synthetic")
  c.train.init_from = ""
  return c


def bench_step(args):
  import jax

  from artsplat_jax.train import data as data_lib
  from artsplat_jax.train import loop
  from artsplat_jax.train import sharding as sh

  if args.probe and args.config:
    raise SystemExit("benchmarks/train.py step: give --probe or --config, not both")
  c = tiny_config(args.stage, args.probe, args.config)
  if args.batch:
    c.data.batch_size = args.batch
  mesh = sh.make_mesh(1, 1, devices=jax.devices()[:1])
  setup = loop.build(c, mesh, lpips_params=loop.load_lpips(c))
  it = data_lib.make_iterator(c.data, "train", process_index=0, process_count=1)
  batches = [
    jax.tree.map(lambda x: jax.device_put(x, setup.batch_sharding), next(it))
    for _ in range(args.steps + 1)
  ]
  t0 = time.perf_counter()
  compiled, info = loop.compile_step(setup, batches[0])
  compile_s = time.perf_counter() - t0
  state = setup.state
  times = []
  for b in batches:
    t0 = time.perf_counter()
    state, m = compiled(state, b, setup.lpips_params)
    jax.block_until_ready(m)
    times.append(time.perf_counter() - t0)
  res = dict(
    bench="tiny_step",
    stage=args.stage,
    probe=args.probe,
    config=args.config,
    size=int(c.data.height),
    batch=int(c.data.batch_size),
    compile_s=round(compile_s, 1),
    step_s_median=round(statistics.median(times[1:]), 3),
    step_s_all=[round(t, 3) for t in times],
    loss=float(m["total"]),
    flops=info.get("flops"),
    peak_bytes=info.get("peak_memory_in_bytes"),
  )
  print(json.dumps(res))


def bench_memory(args):
  import jax

  from artsplat_jax.train import loop
  from artsplat_jax.train import sharding as sh
  from artsplat_jax.train.synthetic import SyntheticSource
  from configs import full_stage1, full_stage2

  c = (full_stage1 if args.stage == 1 else full_stage2).get_config()
  c.data.batch_size = args.batch
  c.train.init_from = ""
  mesh = sh.make_mesh(args.data, args.fsdp)
  lp = None
  if loop.uses_lpips(c):
    from artsplat_jax.losses import lpips as L

    lp = {
      k: jax.ShapeDtypeStruct(s, jax.numpy.float32, sharding=sh.replicated(mesh))
      for k, s in L.expected_shapes().items()
    }
  t0 = time.perf_counter()
  setup = loop.build(c, mesh, lpips_params=lp, abstract_only=True)
  ex = SyntheticSource(
    1, c.data.states, c.data.views, c.data.height, c.data.width, c.data.max_parts
  )[0]
  batch = {
    k: jax.ShapeDtypeStruct((args.batch,) + v.shape, v.dtype, sharding=setup.batch_sharding)
    for k, v in ex.items()
  }
  _, info = loop.compile_step(setup, batch)
  counts = __import__("artsplat_jax.model", fromlist=["x"]).count_by_group(
    setup.state.params, setup.model_cfg
  )
  res = dict(
    bench="full_memory",
    stage=args.stage,
    mesh=dict(mesh.shape),
    batch=args.batch,
    devices=len(jax.devices()),
    compile_s=round(time.perf_counter() - t0, 1),
    params=sum(counts.values()),
    trainable=sum(v for g, v in counts.items() if g in setup.model_cfg.trainable_groups),
    **{k: v for k, v in info.items()},
  )
  print(json.dumps(res))


def main():
  p = argparse.ArgumentParser()
  sub = p.add_subparsers(dest="cmd", required=True)
  s = sub.add_parser("step")
  s.add_argument("--stage", type=int, default=1, choices=(1, 2))
  s.add_argument("--steps", type=int, default=5)
  s.add_argument("--batch", type=int, default=0, help="objects per step (0: the config's)")
  s.add_argument(
    "--probe", default=None, help="a configs/tiny_probe.py argument instead of tiny stage --stage"
  )
  s.add_argument("--config", default=None, help="MODULE:ARG, a config of configs/ instead")
  m = sub.add_parser("memory")
  m.add_argument("--stage", type=int, default=1, choices=(1, 2))
  m.add_argument("--data", type=int, default=1)
  m.add_argument("--fsdp", type=int, default=8)
  m.add_argument("--batch", type=int, default=8)
  args = p.parse_args()
  {"step": bench_step, "memory": bench_memory}[args.cmd](args)


if __name__ == "__main__":
  main()
