"""Scale-out and survival (slow: each test compiles the smoke model's step in subprocesses):
  - 8 simulated CPU devices on a (data 2, fsdp 4) mesh give the single-device parameters;
  - two jax.distributed processes on localhost train the same steps and agree;
  - kill -9 after a checkpoint, resume: the following losses equal an uninterrupted run's.
Subprocesses use this interpreter (sys.executable), a free port and a timeout."""

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]


def env(devices=1):
  e = dict(
    os.environ,
    JAX_PLATFORMS="cpu",
    PYTHONPATH=f"{ROOT}:{ROOT / 'tests'}",
    XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}",
  )
  return e


def free_port():
  with socket.socket() as s:
    s.bind(("localhost", 0))
    return s.getsockname()[1]


SHARDED_VS_SINGLE = textwrap.dedent("""
  import json, jax, numpy as np
  from helpers.train import smoke_config, run_steps
  from artsplat_jax.train import sharding as sh
  c = smoke_config()
  c.data.batch_size = 8
  c.data.num_examples = 24
  c.mesh.min_shard_size = 256          # shard even the smoke model's small arrays
  assert len(jax.devices()) == 8
  multi = sh.make_mesh(2, 4)
  single = sh.make_mesh(1, 1, devices=jax.devices()[:1])
  s8, st8, m8 = run_steps(c, multi, 3)
  n_sharded = sum(1 for x in jax.tree.leaves(st8.params) if not x.sharding.is_fully_replicated)
  s1, st1, m1 = run_steps(c, single, 3)
  p0 = [np.asarray(x, np.float64) for x in jax.tree.leaves(s1.initial_params)]
  a = [np.asarray(x, np.float64) for x in jax.tree.leaves(jax.device_get(st8.params))]
  b = [np.asarray(x, np.float64) for x in jax.tree.leaves(jax.device_get(st1.params))]
  norm = lambda xs: float(np.sqrt(sum(np.sum(x * x) for x in xs)))
  rel = norm([x - y for x, y in zip(a, b)]) / norm(b)
  upd_rel = norm([x - y for x, y in zip(a, b)]) / norm([y - z for y, z in zip(b, p0)])
  leaf_max = max(float(np.max(np.abs(x - y)) / (np.max(np.abs(y)) + 1e-12)) for x, y in zip(a, b))
  print("RESULT " + json.dumps(dict(rel=rel, upd_rel=upd_rel, leaf_max=leaf_max,
        n_sharded=n_sharded, n=len(a), loss8=[float(m["total"]) for m in m8],
        loss1=[float(m["total"]) for m in m1])))
""")


def test_8_devices_match_single_device():
  out = subprocess.run(
    [sys.executable, "-c", SHARDED_VS_SINGLE],
    env=env(8),
    cwd=ROOT,
    capture_output=True,
    text=True,
    timeout=1500,
  )
  lines = [l for l in out.stdout.splitlines() if l.startswith("RESULT ")]
  assert out.returncode == 0 and lines, out.stderr[-3000:]
  r = json.loads(lines[-1][len("RESULT ") :])
  print(r)
  assert r["n_sharded"] > 0, "nothing was sharded over fsdp"
  # Relative to the parameters' norm (the issue's 1e-5) and, stricter, to the size of the two
  # updates themselves: sharded reductions only reorder float sums.
  assert r["rel"] < 1e-5, r
  assert r["upd_rel"] < 1e-2, r
  for x, y in zip(r["loss8"], r["loss1"]):
    assert abs(x - y) <= 1e-5 * abs(y), r


def train_cmd(workdir, *extra):
  return [
    sys.executable,
    str(ROOT / "train.py"),
    "--config=" + str(ROOT / "configs/smoke.py"),
    f"--workdir={workdir}",
    "--config.train.async_checkpoint=False",
    *extra,
  ]


def test_two_processes_agree(tmp_path):
  port = free_port()
  procs = [
    subprocess.Popen(
      train_cmd(
        tmp_path / "w",
        "--config.total_steps=3",
        f"--coordinator_address=localhost:{port}",
        "--num_processes=2",
        f"--process_id={i}",
      ),
      env=env(1),
      cwd=ROOT,
      stdout=subprocess.PIPE,
      stderr=subprocess.STDOUT,
      text=True,
    )
    for i in range(2)
  ]
  outs = []
  try:
    for p in procs:
      outs.append(p.communicate(timeout=1500)[0])
  finally:
    for p in procs:
      if p.poll() is None:
        p.kill()
  done = [[l for l in o.splitlines() if l.startswith("[train] done:")] for o in outs]
  assert all(p.returncode == 0 for p in procs) and all(done), "\n".join(o[-2000:] for o in outs)
  totals = [float(d[-1].split("total ")[1]) for d in done]
  assert totals[0] == totals[1], totals
  assert "process 0 step 3" in done[0][-1] and "process 1 step 3" in done[1][-1]
  rec = [json.loads(l) for l in open(tmp_path / "w" / "metrics.jsonl")]
  assert [r["step"] for r in rec if r["kind"] == "train"] == [1, 2, 3]


def losses(workdir):
  out = {}
  for line in open(workdir / "metrics.jsonl"):
    r = json.loads(line)
    if r["kind"] == "train":
      out.setdefault(r["step"], []).append(r["total"])
  return out


def test_kill9_then_resume_is_exact(tmp_path):
  base = ["--config.total_steps=8", "--config.train.save_every=3"]
  a, b = tmp_path / "a", tmp_path / "b"
  subprocess.run(
    train_cmd(a, *base), env=env(), cwd=ROOT, check=True, timeout=1500, capture_output=True
  )
  p = subprocess.Popen(
    train_cmd(b, *base), env=env(), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
  )
  try:
    deadline = time.time() + 1500
    while not (b / "checkpoints" / "3").is_dir() and time.time() < deadline:
      assert p.poll() is None, "run ended before its first checkpoint"
      time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=60)
  finally:
    if p.poll() is None:
      p.kill()
  first = losses(b)
  assert max(first) < 8, "the run finished before it was killed; nothing was tested"
  subprocess.run(
    train_cmd(b, *base), env=env(), cwd=ROOT, check=True, timeout=1500, capture_output=True
  )
  ref, got = losses(a), losses(b)
  for step in range(4, 9):
    assert got[step][-1] == ref[step][0], (step, got[step], ref[step])
