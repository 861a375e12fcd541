"""The long run of the tiny model (issue 13): the probe configuration chosen on the validation
split, then the stages that turn it into a full model. The argument is the stage:

  pose    the chosen probe `half+stem+widestem+objframe+bins+tokbins+pose_only+lr1e3+ema`
          (configs/tiny_probe.py): 56² frames, conv stem, object-frame cameras with viewpoint
          bins read from the patch tokens, parameter EMA; only the camera losses train
  dense   the same model from the pose stage's EMA parameters with tiny stage 1's losses:
          + depth (weight 3), the joint map (5, with the class-balanced type CE: without it
          the tiny model settles on "static" everywhere, RESULTS issue 8), consistency (0.5)
          and smoothness (0.1), on objects with any number of joints
  render  + L_rgb through the GT-part articulation and the rasterizer (tiny stage 2; LPIPS off:
          its weights are a user-supplied file, `python -m artsplat_jax.losses.lpips convert`)

A stage may carry more configs/tiny_probe.py modifications, '+'-joined after it (probes of
the later stages, e.g. `dense+viewjoints`).

  python train.py --config=configs/tiny_long.py:pose --workdir=runs/tiny_long_pose \
      --config.data.root=data/proc112
  python train.py --config=configs/tiny_long.py:dense --workdir=runs/tiny_long_dense \
      --config.data.root=data/proc112 --config.train.init_from=runs/tiny_long_pose
  python train.py --config=configs/tiny_long.py:render --workdir=runs/tiny_long_render \
      --config.data.root=data/proc112 --config.train.init_from=runs/tiny_long_dense

`--config.train.init_from` may also name an exported model folder, e.g. the bundled
artsplat_jax/assets/tiny (the shipped render stage), to go on training when the work
directories are gone.

Data: the 112² procedural store grown to 2000 train objects (tiny_stage1's build command, then
the same with `--train-extra 1700`). Validation every 1000 steps on 60 validation examples
(the probes' 10 are the split's hardest; RESULTS, session 7). Every stage's step count is
what fits the sessions' CPU time; RESULTS records what each run actually did.
"""

from configs import tiny_probe

CHOSEN = "half+stem+widestem+objframe+bins+tokbins+lr1e3+ema"
STAGES = ("pose", "dense", "render")


def get_config(arg="pose"):
  arg, *extra = (arg or "pose").split("+")
  if arg not in STAGES:
    raise ValueError(f"tiny_long: stage must be one of {STAGES}, got {arg!r}")
  mods = [CHOSEN] + (["pose_only"] if arg == "pose" else []) + extra
  c = tiny_probe.get_config("+".join(mods))
  c.train.eval_every = 1000
  c.train.eval_batches = 60
  c.train.save_every = 1000
  c.train.keep = 4
  if arg == "pose":
    c.total_steps = 42_000
    return c
  c.train.init_from = "runs/tiny_long_pose" if arg == "dense" else "runs/tiny_long_dense"
  c.optim.warmup_steps = 200
  c.loss.joint.type_balance = True
  if arg == "dense":
    c.total_steps = 20_000
  else:  # render
    c.total_steps = 10_000
    c.loss.weights.rgb = 1.0
    c.loss.rgb.lpips_weight = 0.0
    c.optim.lr, c.optim.end_lr = 2e-4, 2e-5
  return c
