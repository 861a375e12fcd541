"""Two-stage training: one sharded jitted step, orbax checkpoints with exact resume.

Entry point: `run(config, workdir)` (see train.py and configs/). Stage 1 and stage 2 are two
configs of the same trainer (stage 2 turns on `loss.weights.rgb` and starts from a stage-1 run).
"""


def run(config, workdir):
  """Train per `config` in `workdir` (lazy import keeps `import artsplat_jax.train` light)."""
  from artsplat_jax.train.loop import run as _run

  return _run(config, workdir)
