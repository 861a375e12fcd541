"""Shared defaults of every experiment config (the paper's optimizer and loss weights).

Experiment files import `base_config()` and override only what differs. Every key is listed
here, so a misspelled override (`--config.optim.lrr=...`) fails loudly (ConfigDict is locked by
absl's config_flags).
"""

import os

import ml_collections


def base_config():
  c = ml_collections.ConfigDict()
  c.seed = 0
  c.total_steps = 80_000

  # --- model: a ModelConfig preset plus field overrides
  c.model = ml_collections.ConfigDict()
  c.model.preset = "full"
  c.model.overrides = ml_collections.ConfigDict()

  # --- data (the training example of docs/INTERFACES.md)
  c.data = ml_collections.ConfigDict()
  c.data.kind = "store"  # "store" (built dataset), "procedural" or "synthetic"
  c.data.root = ""  # store directory
  c.data.batch_size = 1  # objects per global batch (paper: 1 object of 8 images)
  c.data.states = 2
  c.data.views = 4
  c.data.height = 448
  c.data.width = 448
  c.data.max_parts = 7
  c.data.num_examples = 64  # synthetic / procedural: objects in the train split
  c.data.num_val_examples = 4  # synthetic / procedural: objects in the val split
  c.data.seed = 0
  c.data.num_threads = 2
  c.data.num_workers = 0  # grain worker processes (spawned; 0 = in-process)
  c.data.prefetch = 2
  # training curricula (store only; validation always samples the whole hemisphere):
  c.data.view_curriculum = None  # (start_deg, ramp_steps): views near the first, widening
  c.data.max_joints = None  # e.g. 1: single-joint objects only
  c.data.mixed_type_repeat = 1  # draw objects mixing joint types k times as often (1: off)
  c.data.downsample = 1  # store: frames downsampled by this integer factor
  c.data.num_target_views = 0  # store: held-out GT views per state (loss.rgb.target_weight)
  # (height/width are then the downsampled size)

  # --- mesh: data × fsdp (Auto axes; see artsplat_jax/train/sharding.py)
  c.mesh = ml_collections.ConfigDict()
  c.mesh.data = -1
  c.mesh.fsdp = 1
  c.mesh.min_shard_size = 2**14

  # --- optimizer (paper Sec. 4.1)
  c.optim = ml_collections.ConfigDict()
  c.optim.lr = 1e-4
  c.optim.end_lr = 1e-5
  c.optim.warmup_steps = 1000
  c.optim.total_steps = c.get_ref("total_steps")
  c.optim.b1 = 0.9
  c.optim.b2 = 0.95
  c.optim.weight_decay = 0.05
  c.optim.clip_norm = 0.5
  c.optim.mu_dtype = "float32"
  c.optim.lr_mult = ml_collections.ConfigDict({"lora": 0.1})

  # --- losses (paper Sec. 3.4 / 4.1; VGGT's pose/depth settings)
  c.loss = ml_collections.ConfigDict()
  c.loss.weights = ml_collections.ConfigDict(
    dict(
      pose=3.0,
      pose_object=0.0,
      pose_bins=0.0,
      pose_bins_rel=0.0,
      depth=3.0,
      joint=5.0,
      consist=0.5,
      smooth=0.1,
      points=0.0,
      rgb=0.0,
    )
  )
  c.loss.pose = ml_collections.ConfigDict(
    dict(weight_T=1.0, weight_R=1.0, weight_FL=0.5, stage_decay=0.6, min_valid_pixels=100)
  )
  c.loss.depth = ml_collections.ConfigDict(
    dict(gamma=1.0, alpha=0.2, quantile=0.98, min_elements=1000, grad_scales=4)
  )
  # type_balance True: class-balanced CE; theta_beta / d_beta (None: the paper's Huber): the
  # smooth L1 of that scale for the value terms (losses/joint.py)
  c.loss.joint = ml_collections.ConfigDict(
    dict(
      huber_delta_theta=1.0,
      huber_delta_d=1.0,
      type_balance=False,
      theta_beta=ml_collections.config_dict.placeholder(float),
      d_beta=ml_collections.config_dict.placeholder(float),
    )
  )
  c.loss.smooth = ml_collections.ConfigDict(dict(channels=None))
  # VGGT's point-map loss (an auxiliary outside the paper; weight 0 = off; needs the point head)
  c.loss.points = ml_collections.ConfigDict(
    dict(gamma=1.0, alpha=0.2, quantile=0.98, min_elements=1000, normal_scales=3, frame="first")
  )
  c.loss.rgb = ml_collections.ConfigDict(
    dict(
      lpips_weight=0.1,
      lpips_path=os.path.expanduser("~/.cache/artsplat_jax/lpips_vgg16.npz"),
      background=(1.0, 1.0, 1.0),
      gaussian_stride=1,
      # held-out GT views in the rendering loss (needs data.num_target_views > 0; 0 = off,
      # the paper's input-view loss only)
      target_weight=0.0,
    )
  )

  # --- loop
  c.train = ml_collections.ConfigDict()
  c.train.log_every = 10
  c.train.save_every = 1000
  c.train.keep = 3
  c.train.async_checkpoint = True
  c.train.eval_every = 5000  # 0 disables validation
  c.train.eval_batches = 2
  c.train.max_bad_steps = 20
  c.train.init_from = ""  # stage 2: a stage-1 work directory or an exported model folder
  # Parameter-path prefixes that init_from (an exported model folder) may lack: those start
  # from their initialization, e.g. ("view_rel_head",) for a head added to a trained model.
  c.train.init_fresh = ()

  c.log = ml_collections.ConfigDict()
  c.log.tensorboard = False
  return c
