"""Validation metrics of a probe's newest checkpoint over more examples than its training-time
check (10), so one number is not at the mercy of a few argmax flips.

  python benchmarks/diagnostics/val_probe.py /work/runs/s6_c half+stem+objframe+bins+pose_only+lr1e3 \
      --root /work/data_cache/proc112 --batches 60

Prints the mean of each metric over `--batches` validation examples (the val split's iterator:
its objects, state pairs and input views as training validation draws them, in order).
"""

import argparse
from pathlib import Path

from artsplat_jax.train import data as data_lib
from artsplat_jax.train import loop
from artsplat_jax.train import sharding as sh
from artsplat_jax.train import state as state_lib
from artsplat_jax.train.checkpoint import Checkpointer
from configs import tiny_probe


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("workdir")
  ap.add_argument("mods", help="the probe's '+'-joined modifications")
  ap.add_argument("--root", required=True)
  ap.add_argument("--batches", type=int, default=60)
  args = ap.parse_args()
  config = tiny_probe.get_config(args.mods)
  config.data.root = args.root
  config.train.eval_batches = args.batches
  mesh = sh.make_mesh(config.mesh.data, config.mesh.fsdp)
  setup = loop.build(config, mesh)
  ckpt = Checkpointer(Path(args.workdir) / "checkpoints", async_save=False)
  step, state, _ = ckpt.restore_newest(
    state_lib.abstract(setup.state), data_lib.make_iterator(config.data, "train")
  )
  m = loop.evaluate(setup, config, state)
  print(f"step {step}, {args.batches} validation examples:")
  for k in sorted(m):
    print(f"  {k} = {m[k]:.4g}")


if __name__ == "__main__":
  main()
