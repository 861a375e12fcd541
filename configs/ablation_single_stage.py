"""Ablation (paper Table 4, "single-stage joint training"): the rendering loss (MSE + 0.1 LPIPS
through the GT-part articulation) from the first step, one run as long as both stages together.

  python train.py --config=configs/ablation_single_stage.py --workdir=runs/abl_single_stage

The cheap probe of all four ablations: `python benchmarks/ablations.py` (benchmarks/RESULTS.md).
"""

from configs import tiny_stage1, tiny_stage2


def get_config(arg=None):
  c = tiny_stage1.get_config(arg)
  c.total_steps = tiny_stage1.get_config().total_steps + tiny_stage2.get_config().total_steps
  c.loss.weights.rgb = 1.0
  return c
