"""Export a training run's parameters as an inference checkpoint (config.json + params.npz).

  python -m artsplat_jax.train.export --config=configs/tiny_stage2.py --workdir=runs/tiny_stage2
      --out=my_ckpt [--step=N] [--command="..."] [-v 0]

(one command line; `train/export.py` is only that command's name, the code is this module).
`--config` is the run's own config (its model settings must match the checkpoint); where other
settings differ from the run's, which its checkpoint records (overrides not repeated, say), a
warning names them and VERSION.json records the run's. It prints one line; absl's `-v 0`
(`--verbosity=0`) shows orbax's INFO log as well.

The output folder (written by `model.checkpoint_formats`) is what
`artsplat_jax.infer.predict.load_model` reads (and what `artsplat demo` / `reconstruct` use by
default when written to artsplat_jax/assets/tiny). Next to the parameters it writes
VERSION.json: the package version, the git commit, the training step, the config and the exact
command, so a shipped checkpoint says where it came from.
"""

import datetime
import json
import subprocess
import sys
from pathlib import Path

import jax

from artsplat_jax.model import checkpoint_formats


def _git_commit() -> str:
  try:
    return subprocess.run(
      ["git", "rev-parse", "HEAD"],
      capture_output=True,
      text=True,
      cwd=Path(__file__).resolve().parent,
      check=True,
    ).stdout.strip()
  except (OSError, subprocess.CalledProcessError):
    return "unknown"


def config_differences(given: dict, run: dict, prefix: str = "") -> list[str]:
  """'key (given X, run Y)' for every leaf where two config dicts differ (dotted keys)."""
  out = []
  for k in sorted(set(given) | set(run)):
    a, b = given.get(k, "<missing>"), run.get(k, "<missing>")
    if isinstance(a, dict) and isinstance(b, dict):
      out += config_differences(a, b, f"{prefix}{k}.")
    elif a != b:
      out.append(f"{prefix}{k} (given {a!r}, run {b!r})")
  return out


def export(config, workdir, out, step=None, *, extra=None) -> Path:
  """Restore the parameters of `workdir`'s checkpoint `step` (default: latest) into `out`.

  Only the parameters travel (no optimizer state), in float32: their EMA when the run kept one
  (`optim.ema_decay`). VERSION.json's config is the run's own (from the checkpoint's meta): a
  `config` that differs from it (overrides not repeated, say) is named in a warning. Returns the
  output path.
  """
  from artsplat_jax import __version__
  from artsplat_jax.train import loop, sharding
  from artsplat_jax.train import state as state_lib
  from artsplat_jax.train.checkpoint import Checkpointer

  workdir = Path(workdir)
  ckpt = Checkpointer(workdir / "checkpoints", async_save=False)
  steps = ckpt.all_steps()
  if not steps:
    raise FileNotFoundError(f"{workdir}/checkpoints holds no checkpoint to export")
  step = max(steps) if step is None else int(step)
  if step not in steps:
    raise ValueError(f"{workdir}: no checkpoint at step {step} (have {sorted(steps)})")
  mesh = sharding.make_mesh(1, 1, devices=jax.devices()[:1])
  setup = loop.build(config, mesh, abstract_only=True)
  state, meta = ckpt.restore(step, setup.state)  # every checkpoint holds its meta item
  ckpt.close()
  given = json.loads(config.to_json_best_effort())
  run_config = (meta or {}).get("config")
  if run_config is not None and run_config != given:
    # the model's shape matched (the state restored), so only settings such as the schedule
    # or the data root differ: VERSION.json records what the run really trained with
    diffs = config_differences(given, run_config)
    print(
      f"[export] warning: --config differs from the run's own config (its checkpoint "
      f"{step}) at {', '.join(diffs[:8])}{' ...' if len(diffs) > 8 else ''}; VERSION.json "
      f"records the run's",
      file=sys.stderr,
    )
  else:
    run_config = given
  out = checkpoint_formats.save_npz(
    out, setup.model_cfg, jax.device_get(state_lib.eval_params(state))
  )
  stamp = dict(
    artsplat_jax=__version__,
    git_commit=_git_commit(),
    step=step,
    workdir=str(workdir),
    exported=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    config=run_config,
  )
  stamp.update(extra or {})
  checkpoint_formats.write_version(out, stamp)
  return out


def main(argv=None):
  from absl import app, flags
  from ml_collections import config_flags

  config_flags.DEFINE_config_file("config", None, "The run's experiment config.", lock_config=True)
  flags.DEFINE_string("workdir", None, "The run's work directory.")
  flags.DEFINE_string("out", None, "Output checkpoint folder.")
  flags.DEFINE_integer("step", None, "Checkpoint step (default: latest).")
  flags.DEFINE_string("command", "", "The training command(s) to record in VERSION.json.")
  flags.mark_flags_as_required(["config", "workdir", "out"])
  FLAGS = flags.FLAGS
  # --help lists the key flags of the main module (`python -m artsplat_jax.train.export` is a
  # thin wrapper): register ours as its, or --help shows none of them.
  for name in ("config", "workdir", "out", "step", "command"):
    FLAGS.register_key_flag_for_module(sys.argv[0], FLAGS[name])

  def _main(_):
    from absl import logging

    # orbax logs every checkpoint read at INFO through absl: keep the console to our line unless
    # absl's own -v / --verbosity asks for more (e.g. -v 0 for INFO).
    if not FLAGS["verbosity"].present:
      logging.set_verbosity(logging.WARNING)
    extra = {"command": FLAGS.command} if FLAGS.command else None
    out = export(FLAGS.config, FLAGS.workdir, FLAGS.out, FLAGS.step, extra=extra)
    print(f"[export] wrote {out}")

  app.run(_main, argv=argv if argv is not None else sys.argv)


if __name__ == "__main__":
  main()
