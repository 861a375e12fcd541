"""Tiny stage 1 on 2 CPU cores: 112×112, S=2 states × V=4 views, batch 1 object, no rendering.

  python train.py --config=configs/tiny_stage1.py --workdir=runs/tiny_stage1

Data: the procedural store built by
  python -m artsplat_jax.data.build --out data/proc112 --train 300 --val 20 --test 40 \
      --size 112 --states 16 --views 48 --workers 2 --seed 0
(the bundled checkpoint was trained on exactly this build, written to /work/data_cache/proc112)
(`--config.data.root=...` to point elsewhere; `:synthetic` for shapes-only data;
`--config.data.kind=procedural` renders objects on the fly instead).

Trains the tiny model (width 128, 4 AA layers, conv patch embed; every group trainable: there
are no pretrained weights at this size) from scratch with the paper's losses. Expect the total
loss to fall clearly within a few hundred steps.
"""

from configs.common import base_config


def get_config(arg=None):
  c = base_config()
  c.total_steps = 3000
  c.model.preset = "tiny"
  c.data.height = c.data.width = 112
  c.data.batch_size = 1
  c.data.root = "data/proc112"  # relative to the working directory
  c.optim.warmup_steps = 100
  c.optim.lr = 3e-4  # from scratch at tiny width: the paper's 1e-4 is for LoRA fine-tuning
  c.optim.end_lr = 3e-5
  c.train.log_every = 5
  c.train.save_every = 100
  c.train.eval_every = 500
  c.train.eval_batches = 1
  if arg == "synthetic":
    c.data.kind = "synthetic"
  return c
