"""Paper-scale stage 2: resumes full stage 1, adds L_rgb (MSE + 0.1 LPIPS), 40k steps.

  python train.py --config=configs/full_stage2.py --workdir=runs/full_stage2 \
      --config.train.init_from=runs/full_stage1 --config.data.root=/path/to/partnet_store
"""

from configs import full_stage1


def get_config(arg=None):
  c = full_stage1.get_config(arg)
  c.total_steps = 40_000
  c.loss.weights.rgb = 1.0
  c.train.init_from = "runs/full_stage1"
  return c
