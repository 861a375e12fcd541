"""Metric writers: JSONL (always, process 0), TensorBoard via tensorboardX (optional), stdout.

One `MetricWriter.write(step, dict)` call fans out to every back end; values are converted to
Python floats first (a single device->host transfer per logged step). metrics.jsonl is strict
JSON per line (a non-finite loss is written as null).
"""

import json
import time
from pathlib import Path

import jax
import numpy as np

from artsplat_jax import io_json


def to_floats(metrics):
  host = jax.device_get(metrics)
  return {k: float(np.asarray(v)) for k, v in host.items()}


class MetricWriter:
  def __init__(self, workdir, *, tensorboard: bool = False, enabled: bool = True):
    self.enabled = enabled
    self._jsonl = None
    self._tb = None
    if not enabled:
      return
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    self._path = workdir / "metrics.jsonl"
    self._jsonl = open(self._path, "a", buffering=1)
    if tensorboard:
      from tensorboardX import SummaryWriter  # optional dependency, imported only when asked

      self._tb = SummaryWriter(str(workdir / "tb"))

  def write(self, step: int, metrics: dict, prefix: str = "train"):
    if not self.enabled:
      return
    rec = dict(step=int(step), kind=prefix, time=time.time(), **metrics)
    self._jsonl.write(io_json.dumps(rec) + "\n")
    if self._tb is not None:
      for k, v in metrics.items():
        self._tb.add_scalar(f"{prefix}/{k}", v, int(step))

  def text(self, step: int, key: str, value):
    if self.enabled:
      self._jsonl.write(io_json.dumps(dict(step=int(step), kind=key, value=value)) + "\n")

  def drop_after(self, step: int) -> int:
    """Remove the records of steps > `step` (logged by an interrupted run, about to be replayed
    after resuming from checkpoint `step`) and append a `resume` record. Returns how many were
    dropped. TensorBoard event files are left alone (they are append-only)."""
    if not self.enabled:
      return 0
    self._jsonl.close()
    keep, dropped = [], 0
    for line in self._path.read_text().splitlines():
      try:
        later = int(json.loads(line).get("step", 0)) > step
      except (ValueError, AttributeError, TypeError):
        later = False  # keep what we cannot parse rather than lose it
      if later:
        dropped += 1
      else:
        keep.append(line)
    tmp = self._path.with_suffix(".jsonl.tmp")
    tmp.write_text("".join(l + "\n" for l in keep))
    tmp.replace(self._path)
    self._jsonl = open(self._path, "a", buffering=1)
    self._jsonl.write(
      io_json.dumps(dict(step=int(step), kind="resume", time=time.time(), dropped=dropped)) + "\n"
    )
    return dropped

  def close(self):
    if self._jsonl is not None:
      self._jsonl.close()
    if self._tb is not None:
      self._tb.close()


def last_logged(workdir, kind: str = "train", max_step=None) -> dict:
  """The metrics of the last `kind` record in workdir/metrics.jsonl (step <= max_step), or {}."""
  path = Path(workdir) / "metrics.jsonl"
  last = {}
  if not path.is_file():
    return last
  for line in path.read_text().splitlines():
    try:
      rec = json.loads(line)
    except ValueError:
      continue
    if rec.get("kind") == kind and (max_step is None or rec.get("step", 0) <= max_step):
      last = {k: v for k, v in rec.items() if k not in ("step", "kind", "time")}
  return last
