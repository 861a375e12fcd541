"""Paper-scale stage 1: VGGT-1B backbone with LoRA r16/α16, 448², S=2 × V=4, 80k steps.

  python train.py --config=configs/full_stage1.py --workdir=runs/full_stage1 \
      --config.data.root=/path/to/partnet_store --config.mesh.fsdp=4

Backbone frozen except LoRA (0.1× lr) and the state tokens; CSA, joint and Gaussian heads train
(ModelConfig.full's trainable_groups). bf16 backbone compute, fp32 parameters and heads.
Initialise from AnySplat weights with the model package's converter before launching.
"""

from configs.common import base_config


def get_config(arg=None):
  c = base_config()
  c.total_steps = 80_000
  c.model.preset = "full"
  c.model.overrides.dtype = "bfloat16"
  c.model.overrides.remat = True
  c.data.batch_size = 4  # one object per GPU on the paper's 4 GPUs
  c.train.save_every = 2000
  return c
