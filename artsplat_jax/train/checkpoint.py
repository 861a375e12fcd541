"""Checkpoints in the work directory: orbax CheckpointManager (async), keep the last N.

Each checkpoint step holds three items:
  state  the whole TrainState (params, optimizer state, step, RNG, skip counters)
  data   the grain iterator state (one JSON per process), so the input stream resumes exactly
  meta   JSON: config snapshot and a few counters, for humans
Restoring uses abstract arrays carrying the target shardings, so a checkpoint is re-sharded
onto whatever mesh the resumed run uses.

A checkpoint that no longer restores (a truncated file, a half-copied folder) is not fatal:
`restore_newest` warns, moves it aside to `<workdir>/checkpoints_unreadable/<step>` and falls
back to the newest older one that restores (`max_to_keep` keeps those).
"""

import shutil
import sys
from pathlib import Path

import grain
import orbax.checkpoint as ocp


class Checkpointer:
  """Thin wrapper so the rest of the trainer never touches orbax directly."""

  def __init__(self, directory, *, max_to_keep: int = 3, async_save: bool = True):
    self.directory = Path(directory).absolute()
    self._opts = ocp.CheckpointManagerOptions(
      max_to_keep=max_to_keep, create=True, enable_async_checkpointing=async_save
    )
    self._mgr = ocp.CheckpointManager(self.directory, options=self._opts)

  def latest_step(self):
    return self._mgr.latest_step()

  def all_steps(self):
    return list(self._mgr.all_steps())

  def save(self, step: int, state, data_iter=None, meta=None, *, force: bool = False) -> bool:
    items = dict(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta or {}))
    if data_iter is not None:
      items["data"] = grain.checkpoint.CheckpointSave(data_iter)
    return self._mgr.save(int(step), args=ocp.args.Composite(**items), force=force)

  def restore(self, step, abstract_state, data_iter=None):
    """-> (state, meta). `data_iter` (if given) is set to the saved position in place."""
    items = dict(state=ocp.args.StandardRestore(abstract_state), meta=ocp.args.JsonRestore())
    if data_iter is not None:
      items["data"] = grain.checkpoint.CheckpointRestore(data_iter)
    out = self._mgr.restore(int(step), args=ocp.args.Composite(**items))
    return out["state"], out["meta"]

  def restore_newest(self, abstract_state, data_iter=None, *, warn=None):
    """Restore the newest checkpoint that restores -> (step, state, meta), or None if there is
    no checkpoint at all.

    Newer checkpoints that fail to restore are reported through `warn(msg)` (default: stderr)
    with their step and error, then moved to `<directory>_unreadable/<step>` so the resumed run
    can save that step again. Raises RuntimeError naming every step and its error if none
    restores (nothing is moved then).
    """
    warn = warn or (lambda m: print(m, file=sys.stderr, flush=True))
    failed = []
    for step in sorted(self.all_steps(), reverse=True):
      try:
        state, meta = self.restore(step, abstract_state, data_iter)
      except Exception as e:  # orbax raises assorted errors for damaged files
        failed.append((step, _short_error(e)))
        warn(
          f"[train] WARNING: checkpoint step {step} in {self.directory} does not restore "
          f"({failed[-1][1]}); trying the next older one"
        )
        continue
      if failed:
        moved = self._quarantine([s for s, _ in failed])
        warn(
          f"[train] WARNING: resuming from step {step}, the newest checkpoint that restores; "
          f"moved the unreadable step(s) {[s for s, _ in failed]} to {moved}"
        )
      return step, state, meta
    if failed:
      raise RuntimeError(
        f"no checkpoint in {self.directory} restores: "
        + "; ".join(f"step {s}: {m}" for s, m in failed)
        + ". Remove the damaged step folders (or the work directory) to start again."
      )
    return None

  def _quarantine(self, steps) -> Path:
    """Move step folders out of orbax's sight (process 0; the others wait for it)."""
    import jax

    dest = self.directory.parent / f"{self.directory.name}_unreadable"
    if jax.process_index() == 0:
      dest.mkdir(parents=True, exist_ok=True)
      for step in steps:
        target, k = dest / str(step), 1
        while target.exists():
          target, k = dest / f"{step}.{k}", k + 1
        shutil.move(str(self.directory / str(step)), str(target))
    if jax.process_count() > 1:
      from jax.experimental import multihost_utils

      multihost_utils.sync_global_devices("artsplat_checkpoint_quarantine")
    self._mgr.close()  # the manager caches its step list: reopen it
    self._mgr = ocp.CheckpointManager(self.directory, options=self._opts)
    return dest

  def restore_state_only(self, step, abstract_state):
    """Only the train state (e.g. stage 2 starting from a stage-1 run's parameters)."""
    out = self._mgr.restore(
      int(step), args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract_state))
    )
    return out["state"]

  def wait(self):
    self._mgr.wait_until_finished()

  def close(self):
    self._mgr.wait_until_finished()
    self._mgr.close()


def _short_error(e: BaseException, limit: int = 300) -> str:
  """First line of the innermost cause (orbax wraps the useful message several levels deep)."""
  while e.__cause__ is not None:
    e = e.__cause__
  msg = (str(e).strip().splitlines() or [""])[0]
  msg = f"{type(e).__name__}: {msg}"
  return msg if len(msg) <= limit else msg[:limit] + "..."
