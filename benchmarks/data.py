"""Data benchmarks: GT renderer throughput and dataset build time.

    python benchmarks/data.py rays  [--size 128] [--workers 2] [--frames 96]
    python benchmarks/data.py build [--objects 100] [--size 128] [--workers 2] [--out DIR]
    python benchmarks/data.py read  --root DIR      (pipeline examples / s from a built dataset)

`rays`: rays per second of `render_frame` (ray casting + shading, primary rays, one per pixel)
over procedural objects of every category, with `--workers` processes rendering at once (the
target is >= 2 M rays/s on 2 cores). A "ray" is an output pixel: the renderer casts only the
rays that can hit the object (`render.candidate_pixels`; the rest are known background, same
image), and the fraction actually cast is printed too. `--batch V` renders V views of a state per
`raycast_views` call (the builder renders 48); `--reference` times `render_frame_reference` (every
ray cast, the renderer before the fast path). `build`: wall time of the builder CLI for N
procedural objects x 16 states x 48 views (target: 100 objects at 128^2 in <= 15 min on 2 cores).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import shutil
import sys
import tempfile
import time

import numpy as np


def _render_worker(args):
  size, frames, seed, batch, reference = args
  from artsplat_jax.data import build, cameras, render
  from artsplat_jax.data.assets import load_object
  from artsplat_jax.data.procedural import CATEGORIES, generate_object

  tmp = tempfile.mkdtemp()
  scenes = []
  for i, cat in enumerate(CATEGORIES):
    obj = load_object(generate_object(cat, seed + i, os.path.join(tmp, cat)))
    plan = build.plan_object(obj, "train", seed)
    K = cameras.intrinsics(size, size, plan["fov"])
    sc = render.build_scene(obj, plan["states"][0], plan["center"], plan["scale"])
    render.render_frame(sc, None, plan["extrinsics"][0, 0], K, size, size)  # build BVH
    scenes.append((sc, plan["extrinsics"][0], K))
  shutil.rmtree(tmp)
  cast = 0
  for f in range(frames):  # rays the fast path casts (counted outside the timed loop)
    sc, ex, K = scenes[f % len(scenes)]
    cast += len(render.candidate_pixels(sc, ex[f % len(ex)], K, size, size))
  t0 = time.perf_counter()
  c0 = time.process_time()
  n = 0
  hits = 0
  f = 0
  while f < frames:
    sc, ex, K = scenes[f % len(scenes)]
    if reference:
      out = render.render_frame_reference(sc, None, ex[f % len(ex)], K, size, size)
      m = 1
    elif batch <= 1:
      out = render.render_frame(sc, None, ex[f % len(ex)], K, size, size)
      m = 1
    else:
      m = min(batch, frames - f)
      out = render.raycast_views(sc, None, ex[np.arange(f, f + m) % len(ex)], K, size, size)
    n += m * size * size
    hits += int((out["part"] >= 0).sum())
    f += m
  return n, hits, time.perf_counter() - t0, time.process_time() - c0, cast


def bench_rays(a):
  with mp.get_context("spawn").Pool(a.workers) as pool:
    res = pool.map(
      _render_worker, [(a.size, a.frames, 100 * k, a.batch, a.reference) for k in range(a.workers)]
    )
  n = sum(r[0] for r in res)
  hits = sum(r[1] for r in res)
  wall = max(r[2] for r in res)
  cast = 1.0 if a.reference else sum(r[4] for r in res) / n
  how = (
    "render_frame_reference"
    if a.reference
    else f"raycast_views x {a.batch}"
    if a.batch > 1
    else "render_frame"
  )
  print(
    f"rays ({how}): {a.workers} process(es), {n} rays (output pixels) at {a.size}^2 "
    f"({hits / n:.0%} hit the object, {cast:.0%} cast) "
    f"in {wall:.2f} s -> {n / wall / 1e6:.2f} M rays/s "
    f"({n / sum(r[2] for r in res) / 1e6:.2f} M rays/s per process); per CPU second "
    f"{n / sum(r[3] for r in res) / 1e6:.2f} M rays (x {a.workers} = "
    f"{a.workers * n / sum(r[3] for r in res) / 1e6:.2f} M rays/s on {a.workers} idle cores)"
  )


def bench_build(a):
  from artsplat_jax.data import build

  out = a.out or tempfile.mkdtemp(prefix="bench_build_")
  if os.path.exists(out) and not a.out:
    shutil.rmtree(out)
  r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
  s0 = resource.getrusage(resource.RUSAGE_SELF)
  t0 = time.perf_counter()
  fails = build.main(
    [
      "--out",
      out,
      "--train",
      str(a.objects),
      "--size",
      str(a.size),
      "--states",
      "16",
      "--views",
      "48",
      "--workers",
      str(a.workers),
      "--seed",
      "12345",
    ]
  )
  wall = time.perf_counter() - t0
  r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
  s1 = resource.getrusage(resource.RUSAGE_SELF)
  cpu = (
    r1.ru_utime
    + r1.ru_stime
    - r0.ru_utime
    - r0.ru_stime
    + s1.ru_utime
    + s1.ru_stime
    - s0.ru_utime
    - s0.ru_stime
  )
  du = sum(
    os.path.getsize(os.path.join(d, f))
    for d, _, fs in os.walk(os.path.join(out, "objects"))
    for f in fs
  )
  frames = a.objects * 16 * 48
  print(
    f"build: {a.objects} objects x 16 states x 48 views at {a.size}^2 = {frames} frames, "
    f"{a.workers} workers: {wall:.1f} s ({wall / 60:.1f} min, {frames / wall:.0f} frames/s), "
    f"{du / 2**20:.0f} MiB on disk, {fails} failed; CPU {cpu:.0f} s "
    f"({cpu / a.objects:.1f} CPU s/object; on {a.workers} otherwise idle cores about "
    f"{cpu / a.workers / 60:.1f} min)"
  )
  if not a.out:
    shutil.rmtree(out)


def bench_read(a):
  from artsplat_jax.data.pipeline import PipelineConfig, make_dataset

  cfg = PipelineConfig(
    root=a.root, batch_size=a.batch, shard_index=0, shard_count=1, num_workers=a.workers
  )
  it = iter(make_dataset(cfg))
  next(it)
  t0 = time.perf_counter()
  for _ in range(a.batches):
    next(it)
  wall = time.perf_counter() - t0
  print(
    f"read: {a.batches} batches of {a.batch} examples (S=2, V=4) with {a.workers} workers: "
    f"{a.batches * a.batch / wall:.1f} examples/s"
  )


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  sub = p.add_subparsers(dest="cmd", required=True)
  r = sub.add_parser("rays")
  r.add_argument("--size", type=int, default=128)
  r.add_argument("--workers", type=int, default=2)
  r.add_argument("--frames", type=int, default=96)
  r.add_argument(
    "--batch", type=int, default=1, help="views per raycast_views call (1: render_frame)"
  )
  r.add_argument("--reference", action="store_true", help="time render_frame_reference instead")
  b = sub.add_parser("build")
  b.add_argument("--objects", type=int, default=100)
  b.add_argument("--size", type=int, default=128)
  b.add_argument("--workers", type=int, default=2)
  b.add_argument("--out", default=None)
  d = sub.add_parser("read")
  d.add_argument("--root", required=True)
  d.add_argument("--batch", type=int, default=4)
  d.add_argument("--batches", type=int, default=20)
  d.add_argument("--workers", type=int, default=0)
  a = p.parse_args(argv)
  {"rays": bench_rays, "build": bench_build, "read": bench_read}[a.cmd](a)


if __name__ == "__main__":
  sys.exit(main())
