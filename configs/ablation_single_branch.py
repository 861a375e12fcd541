"""Ablation (paper Table 4, "w/o Inv/Var split"): one 11-channel joint decoder, no FiLM.

  python train.py --config=configs/ablation_single_branch.py --workdir=runs/abl_single
  python train.py --config=configs/ablation_single_branch.py:stage2 --workdir=runs/abl_single2 \
      --config.train.init_from=runs/abl_single

The cheap probe of all four ablations: `python benchmarks/ablations.py` (benchmarks/RESULTS.md).
"""

from configs import tiny_stage2


def get_config(arg=None):
  return tiny_stage2.stage_config(arg, joint_head_mode="single")
