"""Resuming a run: a damaged newest checkpoint is reported and skipped (the newest one that
restores is used), metrics.jsonl keeps each step once, and a finished run says so (no `nan`).

The fast test saves real train states at two steps without training (so no train step is
compiled) and uses total_steps <= the fallback step; the slow one trains, corrupts, resumes and
trains on through train.py, as a user would."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import pytest
from helpers.train import smoke_config

ROOT = Path(__file__).resolve().parents[1]


def _truncate_largest(step_dir: Path) -> Path:
  f = max((p for p in step_dir.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
  os.truncate(f, 1000)
  return f


def _steps(workdir, kind="train"):
  return [
    json.loads(l)["step"] for l in open(workdir / "metrics.jsonl") if json.loads(l)["kind"] == kind
  ]


def test_damaged_newest_checkpoint_falls_back_and_finished_run_says_so(tmp_path, capsys):
  from artsplat_jax.train import data as data_lib
  from artsplat_jax.train import loop, sharding
  from artsplat_jax.train.checkpoint import Checkpointer
  from artsplat_jax.train.logging import MetricWriter

  c = smoke_config()
  c.total_steps = 3
  work = tmp_path / "w"
  setup = loop.build(c, sharding.make_mesh(1, 1))
  it = data_lib.make_iterator(c.data, "train")
  ck = Checkpointer(work / "checkpoints", max_to_keep=3, async_save=False)
  for step in (3, 6):
    ck.save(step, setup.state.replace(step=jnp.asarray(step, setup.state.step.dtype)), it)
  ck.close()
  w = MetricWriter(work)
  for step in range(1, 7):  # what the interrupted run logged
    w.write(step, dict(total=10.0 + step))
  w.close()
  _truncate_largest(work / "checkpoints" / "6")

  last = loop.run(c, work)
  out = capsys.readouterr()
  assert "checkpoint step 6" in out.err and "does not restore" in out.err
  assert "resuming from step 3" in out.err
  assert (work / "checkpoints_unreadable" / "6").is_dir()
  assert not (work / "checkpoints" / "6").exists()
  assert _steps(work) == [1, 2, 3]  # the records of steps 4..6 are dropped
  assert _steps(work, "resume") == [3]
  assert "already finished: step 3" in out.out and "nan" not in out.out
  assert "total 13.0" in out.out and last["total"] == 13.0


def test_no_checkpoint_restores_is_a_clear_error(tmp_path):
  from artsplat_jax.train import loop, sharding
  from artsplat_jax.train.checkpoint import Checkpointer

  c = smoke_config()
  setup = loop.build(c, sharding.make_mesh(1, 1))
  ck = Checkpointer(tmp_path / "checkpoints", async_save=False)
  ck.save(3, setup.state)
  _truncate_largest(tmp_path / "checkpoints" / "3")
  with pytest.raises(RuntimeError, match="no checkpoint .* restores: step 3"):
    ck.restore_newest(setup.state, warn=lambda m: None)
  assert (tmp_path / "checkpoints" / "3").is_dir()  # nothing moved when nothing restores
  ck.close()


@pytest.mark.slow
def test_train_py_resumes_past_a_truncated_checkpoint(tmp_path):
  env = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(ROOT))
  work = tmp_path / "w"

  def train(*extra):
    return subprocess.run(
      [
        sys.executable,
        str(ROOT / "train.py"),
        f"--config={ROOT / 'configs/smoke.py'}",
        f"--workdir={work}",
        *extra,
      ],
      env=env,
      cwd=ROOT,
      capture_output=True,
      text=True,
      timeout=1500,
    )

  assert train().returncode == 0  # steps 1..6, ckpts 3, 6
  _truncate_largest(work / "checkpoints" / "6")
  r = train("--config.total_steps=9")
  assert r.returncode == 0, r.stderr[-3000:]
  assert "checkpoint step 6" in r.stderr and "resuming from step 3" in r.stderr
  assert "Traceback" not in r.stderr
  assert _steps(work) == list(range(1, 10))  # each step once
  r = train("--config.total_steps=9")
  assert r.returncode == 0 and "already finished: step 9" in r.stdout
  assert "nan" not in r.stdout
