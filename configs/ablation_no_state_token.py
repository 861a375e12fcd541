"""Ablation (paper Table 4, "w/o state token conditioning"): no state tokens, hence no CSA and
no FiLM; both joint-head branches decode the same fused features.

  python train.py --config=configs/ablation_no_state_token.py --workdir=runs/abl_no_state
  python train.py --config=configs/ablation_no_state_token.py:stage2 --workdir=runs/abl_no_state2 \
      --config.train.init_from=runs/abl_no_state

The cheap probe of all four ablations: `python benchmarks/ablations.py` (benchmarks/RESULTS.md).
"""

from configs import tiny_stage2


def get_config(arg=None):
  return tiny_stage2.stage_config(arg, use_state_tokens=False, use_csa=False)
