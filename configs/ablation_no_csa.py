"""Ablation (paper Table 4, "w/o cross-state attention"): the tiny model without the CSA block.

State tokens stay; c_inv / c_var are the raw per-state token summaries z^bb_s instead of CSA's
z̃_s. Both stages, as the full model:

  python train.py --config=configs/ablation_no_csa.py --workdir=runs/abl_no_csa
  python train.py --config=configs/ablation_no_csa.py:stage2 --workdir=runs/abl_no_csa2 \
      --config.train.init_from=runs/abl_no_csa

The cheap probe of all four ablations: `python benchmarks/ablations.py` (benchmarks/RESULTS.md).
"""

from configs import tiny_stage2


def get_config(arg=None):
  return tiny_stage2.stage_config(arg, use_csa=False)
