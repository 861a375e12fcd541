"""Validation metrics of a probe's newest checkpoint over more examples than its training-time
check (10), so one number is not at the mercy of a few argmax flips.

  python benchmarks/diagnostics/val_probe.py /work/runs/s6_c half+stem+objframe+bins+pose_only+lr1e3 \
      --root /work/data_cache/proc112 --batches 60

Prints the mean of each metric over `--batches` validation examples (the val split's iterator:
its objects, state pairs and input views as training validation draws them, in order).
`--per-frame` adds how the relative rotation errors of the frames other than frame 0 are
distributed (quantiles, the share above 30° and 90°: front/back flips show as a second mode near
180°) and, for `objframe` probes, the same for each frame's own object-frame rotation.
"""

import argparse
from pathlib import Path

import jax
import numpy as np

from artsplat_jax import geometry as geo
from artsplat_jax import model as model_lib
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
  ap.add_argument("--per-frame", action="store_true", help="error distribution over frames")
  args = ap.parse_args()
  config = tiny_probe.get_config(args.mods)
  # examples of the probe's own training-time check (eval_batches × batch size, before --batches)
  check_examples = config.train.eval_batches * config.data.batch_size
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
  if args.per_frame:
    per_frame(setup, config, state, check_examples)


def _describe(name, err):
  q = np.percentile(err, [10, 25, 50, 75, 90])
  print(
    f"  {name}: {err.size} frames, mean {err.mean():.1f}°, quantiles 10/25/50/75/90 % "
    + " / ".join(f"{x:.1f}" for x in q)
    + f"°, > 30°: {np.mean(err > 30):.0%}, > 90°: {np.mean(err > 90):.0%}"
  )


def per_frame(setup, config, state, check_examples):
  """Distribution of per-frame rotation errors over the same validation examples; the first
  `check_examples` are the training-time check's."""

  @jax.jit
  def errors(params, ex):
    p = model_lib.apply(setup.graphdef, params, ex["images"])
    rel = geo.rotation_angle(
      p.extrinsics[..., :3].reshape(-1, 3, 3)[1:], ex["extrinsics"][..., :3].reshape(-1, 3, 3)[1:]
    )
    obj = None
    if p.pose_enc_object_list is not None:
      q = geo.xyzw_to_wxyz(p.pose_enc_object_list[-1, ..., 3:7]).reshape(-1, 4)
      obj = geo.rotation_angle(
        geo.quat_to_rotmat(q), ex["object_extrinsics"][..., :3].reshape(-1, 3, 3)
      )
    return rel, obj

  params = state_lib.eval_params(state)  # the EMA when the run keeps one, as evaluation
  it = data_lib.make_iterator(config.data, "val")
  rel, obj = [], []
  for _ in range(config.train.eval_batches):
    batch = next(it)
    for b in range(batch["images"].shape[0]):
      r, o = errors(params, jax.tree.map(lambda x: x[b], batch))
      rel.append(np.degrees(np.asarray(r)))
      if o is not None:
        obj.append(np.degrees(np.asarray(o)))
  _describe("relative to frame 0", np.concatenate(rel))
  first = min(check_examples, len(rel))
  print(
    f"  mean over the first {first} examples (the training-time check's): "
    f"{np.concatenate(rel[:first]).mean():.1f}°, over the rest: "
    + (f"{np.concatenate(rel[first:]).mean():.1f}°" if len(rel) > first else "–")
  )
  if obj:
    _describe("object frame", np.concatenate(obj))


if __name__ == "__main__":
  main()
