"""Train ArtSplat. Everything but flag parsing lives in `artsplat_jax.train`.

  python train.py --config=configs/tiny_stage1.py --workdir=runs/tiny_stage1
  python train.py --config=configs/smoke.py --workdir=/tmp/smoke --config.total_steps=10

Multi-host: pass --coordinator_address/--num_processes/--process_id (or set them in the
environment JAX understands) and every process runs the same command.
"""

from absl import app, flags, logging
from ml_collections import config_flags

FLAGS = flags.FLAGS
config_flags.DEFINE_config_file("config", None, "Experiment config file.", lock_config=True)
flags.DEFINE_string("workdir", None, "Checkpoints and metrics go here; resumes if present.")
flags.DEFINE_string("coordinator_address", None, "host:port of process 0 (multi-process).")
flags.DEFINE_integer("num_processes", None, "Number of processes (multi-process).")
flags.DEFINE_integer("process_id", None, "Index of this process (multi-process).")
flags.mark_flags_as_required(["config", "workdir"])


def main(argv):
  del argv
  # orbax logs every checkpoint write at INFO through absl; keep the console for the progress bar.
  logging.set_verbosity(logging.WARNING)
  import jax

  if FLAGS.num_processes and FLAGS.num_processes > 1:
    jax.distributed.initialize(
      coordinator_address=FLAGS.coordinator_address,
      num_processes=FLAGS.num_processes,
      process_id=FLAGS.process_id,
      initialization_timeout=120,
    )
  import artsplat_jax.train

  artsplat_jax.train.run(FLAGS.config, FLAGS.workdir)


if __name__ == "__main__":  # grain workers spawn: the guard is required
  app.run(main)
