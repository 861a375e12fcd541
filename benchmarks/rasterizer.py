"""Rasterizer benchmark (issue #3): forward and forward+backward times, memory, pair efficiency.

Scene (`splat.scenes.frustum_scene`): N Gaussians uniform in a 53-degree frustum at depths 2-6,
per-axis scales log-uniform in [0.015, 0.06], random rotations, opacity sigmoid(N(0, 1)), SH
degree 4, camera at the origin, f = W, centred principal point, white background.

"fwd" = colour, alpha and depth maps; "f+b" = value and gradients of sum(colour * c1) +
sum(depth * c2) (fixed random cotangents) w.r.t. means, quats, scales, opacities, sh and the
view matrix. Buckets come from one planning render (`plan_buckets`), outside the timing.
Each configuration runs in a fresh subprocess so that its peak RSS is its own.

Usage:
  python benchmarks/rasterizer.py                       # full grid, both backends where sane
  python benchmarks/rasterizer.py --n 10000 --sizes 128 --backends native,xla --dense
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")


def _timed(fn, args, repeats):
  """(first call s, best wall s, CPU s of that best run) for fn(*args)."""
  import jax

  t0 = time.perf_counter()
  jax.block_until_ready(fn(*args))
  first = time.perf_counter() - t0
  best = (float("inf"), float("inf"))
  for _ in range(repeats):
    w, c = time.perf_counter(), time.process_time()
    jax.block_until_ready(fn(*args))
    run = (time.perf_counter() - w, time.process_time() - c)
    best = min(best, run)
  return first, best[0], best[1]


def _pair_stats(args, size, out, tile_capacity, backend):
  """Useful pairs (analytic alpha >= 1/255 ellipse areas) and evaluated pairs (upper bounds
  before early termination) of the scene; numpy on the host."""
  import jax
  import numpy as np

  from artsplat_jax.splat.composite import PIXELS
  from artsplat_jax.splat.projection import project_gaussians
  from artsplat_jax.splat.tiles import tile_grid, tile_rects

  proj = jax.jit(project_gaussians, static_argnums=(6, 7))(*args[:4], args[5], args[6], size, size)
  valid = np.asarray(proj.valid)
  con = np.asarray(proj.conics, np.float64)[valid]
  o = np.asarray(proj.opacities, np.float64)[valid]
  det_conic = con[:, 0] * con[:, 2] - con[:, 1] ** 2
  log_term = np.log(np.maximum(o * 255.0, 1.0))
  useful = float(np.sum(2 * np.pi * log_term / np.sqrt(det_conic)))  # area = 2 pi L sqrt(det S)
  grid = tile_grid(size, size)
  rects = np.asarray(tile_rects(proj.means2d, proj.radii, grid))[valid]
  if backend == "native":
    # 8-pixel half rows (in covered tiles) that each entry's widened alpha >= 1/255 chord
    # reaches: what the native compositor evaluates at most (splat/native/raster_cpu.cc).
    l2 = 2 * log_term * 1.0001 + 1e-4
    ey = np.sqrt(l2 * con[:, 0] / det_conic) + 1
    uv = np.asarray(proj.means2d, np.float64)[valid]
    a, b = con[:, 0], con[:, 1]
    lo = np.maximum(np.floor(uv[:, 1] - ey - 0.5), rects[:, 2] * 16)
    hi = np.minimum(np.ceil(uv[:, 1] + ey - 0.5) + 1, rects[:, 3] * 16)
    xmin, xmax = rects[:, 0] * 16, rects[:, 1] * 16 - 1
    evaluated = 0.0
    for k in range(int(np.max(hi - lo, initial=0))):
      row = lo + k
      live = row < hi
      dy = uv[:, 1] - (row + 0.5)
      disc = a * l2 - det_conic * dy * dy
      live &= disc >= 0
      cen = uv[:, 0] - 0.5 + b / a * dy
      half = np.sqrt(np.maximum(disc, 0)) / a + 1
      first = np.floor(np.maximum(cen - half, xmin) / 8)
      last = np.floor(np.minimum(cen + half, xmax) / 8)
      evaluated += 8.0 * float(np.sum(np.where(live, np.maximum(last - first + 1, 0), 0)))
  else:
    # Lockstep: every tile of a group runs to the group's busiest tile (chunk-rounded).
    counts = np.zeros((grid.grid_h, grid.grid_w), np.int64)
    for x0, x1, y0, y1 in rects:
      counts[y0:y1, x0:x1] += 1
    counts = counts.ravel()
    tg, chunk = 64, 32
    evaluated = 0.0
    for g in range(0, counts.size, tg):
      m = counts[g : g + tg].max()
      evaluated += -(-m // chunk) * chunk * min(tg, counts.size - g) * PIXELS
  return dict(
    visible=int(valid.sum()),
    useful_pairs=useful,
    evaluated_pairs=evaluated,
    tile_pairs=int(out.n_pairs),
    max_tile_count=int(out.max_tile_count),
    tile_capacity=tile_capacity,
  )


def run_one(n, size, backend, repeats, dense, seed=0):
  import jax
  import jax.numpy as jnp
  import numpy as np

  from artsplat_jax import splat
  from artsplat_jax.splat.scenes import frustum_scene

  scene = frustum_scene(n, size, size, seed=seed)
  args = [jnp.asarray(a) for a in scene.args()]
  bg = jnp.ones(3)
  rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
  res = dict(n=n, size=size, backend=backend)
  if backend == "dense":
    kw, stats = {}, {}
  else:
    plan = splat.render(*args, size, size, bg, backend=backend)
    cap, tcap = splat.plan_buckets(plan.n_pairs, plan.max_tile_count)
    kw = dict(capacity=cap, tile_capacity=tcap, backend=backend)
    out = splat.render(*args, size, size, bg, **kw)
    assert not bool(out.overflow)
    stats = _pair_stats(args, size, out, tcap, backend)

  render = splat.render_dense if backend == "dense" else splat.render
  rng = np.random.default_rng(1)
  c1 = jnp.asarray(rng.normal(size=(size, size, 3)), jnp.float32)
  c2 = jnp.asarray(rng.normal(size=(size, size)), jnp.float32) * 0.1

  def maps(*a):
    r = render(*a, size, size, bg, **kw)
    return r.color, r.alpha, r.depth

  def loss(*a):
    r = render(*a, size, size, bg, **kw)
    return jnp.sum(r.color * c1) + jnp.sum(r.depth * c2)

  fwd = jax.jit(maps)
  fb = jax.jit(jax.value_and_grad(loss, argnums=tuple(range(6))))
  first, wall, cpu = _timed(fwd, args, repeats)
  res.update(fwd_first_s=first, fwd_s=wall, fwd_cpu_s=cpu)
  if dense != "fwd-only":
    first, wall, cpu = _timed(fb, args, repeats)
    res.update(fb_first_s=first, fb_s=wall, fb_cpu_s=cpu)
  res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
  res["rss_before_mb"] = rss0
  res.update(stats)
  return res


def main():
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  p.add_argument("--n", default="10000,100000,400000")
  p.add_argument("--sizes", default="128,256,448")
  p.add_argument("--backends", default="native")
  p.add_argument("--xla-max", type=int, default=100000, help="largest N run on the XLA backend")
  p.add_argument("--dense", action="store_true", help="also time the dense twin where it fits")
  p.add_argument(
    "--dense-max-pairs",
    type=float,
    default=2e8,
    help="dense forward only if N*H*W <= this; f+b if <= this / 2",
  )
  p.add_argument("--repeats", type=int, default=3)
  p.add_argument("--json", default=None, help="append JSON lines here")
  p.add_argument(
    "--one", nargs=4, metavar=("N", "SIZE", "BACKEND", "DENSE"), help=argparse.SUPPRESS
  )
  a = p.parse_args()
  if a.one:
    print(json.dumps(run_one(int(a.one[0]), int(a.one[1]), a.one[2], a.repeats, a.one[3])))
    return

  from tqdm import tqdm

  jobs = []
  for n in map(int, a.n.split(",")):
    for s in map(int, a.sizes.split(",")):
      for b in a.backends.split(","):
        if b == "xla" and n > a.xla_max:
          continue
        jobs.append((n, s, b, "full"))
      if a.dense and n * s * s <= a.dense_max_pairs:
        jobs.append((n, s, "dense", "full" if n * s * s <= a.dense_max_pairs / 2 else "fwd-only"))
  rows = []
  for n, s, b, d in tqdm(jobs, desc="configs"):
    cmd = [sys.executable, __file__, "--one", str(n), str(s), b, d, "--repeats", str(a.repeats)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
      tqdm.write(f"FAILED {n} {s} {b}: {proc.stderr[-1500:]}")
      continue
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    rows.append(r)
    tqdm.write(json.dumps(r))
    if a.json:
      with open(a.json, "a") as f:
        f.write(json.dumps(r) + "\n")
  print(table(rows))


def table(rows):
  head = (
    "| N | size | backend | fwd ms (CPU ms) | f+b ms (CPU ms) | f+b / fwd | first call fwd / f+b s "
    "| peak RSS MB | tile pairs | evaluated / useful pairs |"
  )
  out = [head, "|" + "---|" * (head.count("|") - 1)]
  for r in rows:
    fb = f"{r['fb_s'] * 1e3:.0f} ({r['fb_cpu_s'] * 1e3:.0f})" if "fb_s" in r else "-"
    ratio = f"{r['fb_s'] / r['fwd_s']:.1f}" if "fb_s" in r else "-"
    first = f"{r['fwd_first_s']:.1f} / {r.get('fb_first_s', float('nan')):.1f}"
    eff = f"{r['evaluated_pairs'] / r['useful_pairs']:.2f}" if "useful_pairs" in r else "-"
    out.append(
      f"| {r['n']} | {r['size']}² | {r['backend']} | {r['fwd_s'] * 1e3:.0f} "
      f"({r['fwd_cpu_s'] * 1e3:.0f}) | {fb} | {ratio} | {first} | "
      f"{r['peak_rss_mb']:.0f} | {r.get('tile_pairs', '-')} | {eff} |"
    )
  return "\n".join(out)


if __name__ == "__main__":
  main()
