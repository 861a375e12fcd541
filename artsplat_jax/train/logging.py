"""Metric writers: JSONL (always, process 0), TensorBoard via tensorboardX (optional), stdout.

One `MetricWriter.write(step, dict)` call fans out to every back end; values are converted to
Python floats first (a single device->host transfer per logged step).
"""

import json
import time
from pathlib import Path

import jax
import numpy as np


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
    self._jsonl = open(workdir / "metrics.jsonl", "a", buffering=1)
    if tensorboard:
      from tensorboardX import SummaryWriter  # optional dependency, imported only when asked
      self._tb = SummaryWriter(str(workdir / "tb"))

  def write(self, step: int, metrics: dict, prefix: str = "train"):
    if not self.enabled:
      return
    rec = dict(step=int(step), kind=prefix, time=time.time(), **metrics)
    self._jsonl.write(json.dumps(rec) + "\n")
    if self._tb is not None:
      for k, v in metrics.items():
        self._tb.add_scalar(f"{prefix}/{k}", v, int(step))

  def text(self, step: int, key: str, value):
    if self.enabled:
      self._jsonl.write(json.dumps(dict(step=int(step), kind=key, value=value)) + "\n")

  def close(self):
    if self._jsonl is not None:
      self._jsonl.close()
    if self._tb is not None:
      self._tb.close()
