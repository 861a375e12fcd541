"""Ablation: tiny stage 1 without L_consist and L_smooth (the joint map's structural terms).

python train.py --config=configs/ablation_no_consist_smooth.py --workdir=runs/abl_no_cs
"""

from configs import tiny_stage1


def get_config(arg=None):
  c = tiny_stage1.get_config(arg)
  c.loss.weights.consist = 0.0
  c.loss.weights.smooth = 0.0
  return c
