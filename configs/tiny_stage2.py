"""Tiny stage 2: resumes tiny stage 1 and adds L_rgb = MSE + 0.1 LPIPS through the GT-part
articulation and the rasterizer.

  python train.py --config=configs/tiny_stage2.py --workdir=runs/tiny_stage2 \
      --config.train.init_from=runs/tiny_stage1

Needs the LPIPS weights (`python -m artsplat_jax.losses.lpips convert ...`; the trainer says how).
"""

from configs import tiny_stage1


def get_config(arg=None):
  c = tiny_stage1.get_config(arg)
  c.total_steps = 1500
  c.loss.weights.rgb = 1.0
  c.optim.warmup_steps = 50
  c.train.init_from = "runs/tiny_stage1"
  return c


def stage_config(arg=None, **model_overrides):
  """Stage 1 (`arg` None or "stage1") or stage 2 (`arg` "stage2") of the tiny model with these
  ModelConfig overrides: the shared body of the architecture ablations (configs/ablation_*.py)."""
  if arg not in (None, "", "stage1", "stage2"):
    raise ValueError(f"config argument must be 'stage1' or 'stage2', got {arg!r}")
  c = get_config() if arg == "stage2" else tiny_stage1.get_config()
  c.model.overrides = dict(model_overrides)
  return c
