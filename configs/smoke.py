"""Smoke run (seconds to minutes on CPU): a very small model on synthetic data, both stages.

python train.py --config=configs/smoke.py --workdir=/tmp/smoke          # stage 1
python train.py --config=configs/smoke.py:stage2 --workdir=/tmp/smoke2  # stage 2 (needs LPIPS
                                                     # weights; or --config.loss.rgb.lpips_weight=0)
"""

from configs.common import base_config


def get_config(arg=None):
  c = base_config()
  c.total_steps = 6
  c.model.preset = "tiny"
  c.model.overrides = dict(
    img_size=56,
    embed_dim=32,
    depth=2,
    num_heads=2,
    camera_num_heads=2,
    csa_num_heads=2,
    dpt_features=16,
    dpt_out_channels=(8, 16, 32, 32),
    intermediate_layer_idx=(0, 1, 1, 1),
    gs_head_features_2=16,
    depth_head_features_2=8,
    joint_head_features_2=8,
    sh_degree=1,
  )
  c.data.kind = "synthetic"
  c.data.height = c.data.width = 56
  c.data.views = 2
  c.data.batch_size = 2
  c.data.num_examples = 8
  c.optim.warmup_steps = 2
  c.optim.lr = 1e-3
  c.train.log_every = 1
  c.train.save_every = 3
  c.train.eval_every = 0
  c.train.async_checkpoint = False
  if arg == "stage2":
    c.loss.weights.rgb = 1.0
  return c
