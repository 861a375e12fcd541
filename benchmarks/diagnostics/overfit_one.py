"""Can the tiny model's camera path overfit ONE fixed example's per-frame object-frame cameras?

  python benchmarks/diagnostics/overfit_one.py [PROBE_ARG] [LR] [clip]

PROBE_ARG: a configs/tiny_probe.py argument (default half+objframe+pose_first); `clip` uses the
trainer's optimizer (clip 0.5, AdamW b2 0.95, wd 0.05) instead of plain Adam. Reads the first
training example of the store in $FIT8_ROOT (default /work/data_cache/fit8, built with `python -m artsplat_jax.data.build --out /work/data_cache/fit8 --train 8 --val 2
--test 0 --size 112 --states 16 --views 48 --workers 1 --seed 0`). Prints the object-frame
rotation L1 every 25 steps (benchmarks/RESULTS.md, session 5)."""

import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from artsplat_jax import geometry as g
from artsplat_jax.losses import pose_object_loss
from artsplat_jax.model import apply, init
from artsplat_jax.train import loop
from artsplat_jax.train.data import make_iterator
from configs import tiny_probe

arg = sys.argv[1] if len(sys.argv) > 1 else "half+objframe+pose_first"
lr = float(sys.argv[2]) if len(sys.argv) > 2 else 1e-3
c = tiny_probe.get_config(arg)
c.data.root = os.environ.get("FIT8_ROOT", "/work/data_cache/fit8")
mcfg = loop.model_config(c)
it = make_iterator(c.data, "train", process_index=0, process_count=1)
ex = {k: jnp.asarray(np.asarray(v)[0]) for k, v in next(it).items()}
graphdef, params = init(mcfg, 0)
opt = (
  optax.chain(optax.clip_by_global_norm(0.5), optax.adamw(lr, b1=0.9, b2=0.95, weight_decay=0.05))
  if "clip" in sys.argv
  else optax.adam(lr)
)
st = opt.init(params)


def loss_fn(p):
  pr = apply(graphdef, p, ex["images"])
  return pose_object_loss(pr, ex, c.loss.pose)["pose_object_R"], pr.pose_enc_object_list[-1]


@jax.jit
def step(p, s):
  (l, enc), gr = jax.value_and_grad(loss_fn, has_aux=True)(p)
  u, s = opt.update(gr, s, p)
  return optax.apply_updates(p, u), s, l, enc


gt = g.extri_intri_to_pose_encoding(ex["object_extrinsics"], ex["intrinsics"], 56, 56)
t0 = time.time()
for i in range(301):
  params, st, l, enc = step(params, st)
  if i % 25 == 0:
    print(
      i,
      f"R-loss {float(l):.4f}",
      "pred q std over frames",
      np.asarray(enc[..., 3:7]).reshape(-1, 4).std(0).round(3),
      f"{time.time() - t0:.0f}s",
      flush=True,
    )
print("gt q std over frames", np.asarray(gt[..., 3:7]).reshape(-1, 4).std(0).round(3))
