"""Checkpoints in the work directory: orbax CheckpointManager (async), keep the last N.

Each checkpoint step holds three items:
  state  the whole TrainState (params, optimizer state, step, RNG, skip counters)
  data   the grain iterator state (one JSON per process), so the input stream resumes exactly
  meta   JSON: config snapshot and a few counters, for humans
Restoring uses abstract arrays carrying the target shardings, so a checkpoint is re-sharded
onto whatever mesh the resumed run uses.
"""

from pathlib import Path

import grain
import orbax.checkpoint as ocp


class Checkpointer:
  """Thin wrapper so the rest of the trainer never touches orbax directly."""

  def __init__(self, directory, *, max_to_keep: int = 3, async_save: bool = True):
    self.directory = Path(directory).absolute()
    opts = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True,
                                        enable_async_checkpointing=async_save)
    self._mgr = ocp.CheckpointManager(self.directory, options=opts)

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

  def restore_state_only(self, step, abstract_state):
    """Only the train state (e.g. stage 2 starting from a stage-1 run's parameters)."""
    out = self._mgr.restore(int(step), args=ocp.args.Composite(
        state=ocp.args.StandardRestore(abstract_state)))
    return out["state"]

  def wait(self):
    self._mgr.wait_until_finished()

  def close(self):
    self._mgr.wait_until_finished()
    self._mgr.close()
