"""Inference benchmarks: post-processing of 8 x 448^2 per-pixel Gaussians, and end-to-end
`reconstruct` with the tiny model on CPU.

  JAX_PLATFORMS=cpu python benchmarks/infer.py [--size 448] [--repeats 3] [--cache /tmp/artsplat_bench]

Post-processing input: the oracle's per-pixel Gaussians of one procedural cabinet rendered at
`size` (2 states x 4 views), with every pixel kept (background pixels become Gaussians on a far
sphere, as a model without a foreground mask produces) and the model path's raw channels (83,
voxel merge on raw values, then AnySplat's activation) -- the worst case of
`infer.reconstruction.postprocess`. End to end: `artsplat reconstruct` on 2 x 4 PNGs with a tiny
model (random weights of ModelConfig.tiny(), the same compute as a trained one).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402


def _eval_example(size: int, cache: Path):
  from artsplat_jax.data import build
  from artsplat_jax.data.pipeline import load_eval_example

  root = cache / f"ds{size}"
  if not (root / "manifest.json").is_file() or not load_eval_example_ok(root):
    build.main(
      [
        "--out",
        str(root),
        "--test",
        "1",
        "--categories",
        "cabinet",
        "--seed",
        "3",
        "--size",
        str(size),
        "--workers",
        "1",
        "--no-progress",
      ]
    )
  return load_eval_example(root, 0)


def load_eval_example_ok(root) -> bool:
  from artsplat_jax.data import store

  return bool(store.read_manifest(root)["splits"].get("test"))


def bench_postprocess(size: int, repeats: int, cache: Path) -> dict:
  import jax

  from artsplat_jax.infer.oracle import oracle_predictions
  from artsplat_jax.infer.predict import raw_activation
  from artsplat_jax.infer.reconstruction import PostConfig, postprocess

  ex = _eval_example(size, cache)
  pred = oracle_predictions(ex)
  # writable copies (the background's means are overwritten below)
  g = pred["gaussians"] = jax.tree.map(np.array, pred["gaussians"])
  mask = pred.pop("valid")
  pred["joint_map"] = np.array(pred["joint_map"])
  rng = np.random.default_rng(0)
  bg = ~mask
  far = rng.normal(size=(int(bg.sum()), 3)).astype(np.float32)
  g.means[bg] = 3.0 * far / np.linalg.norm(far, axis=-1, keepdims=True)
  jm = pred["joint_map"]
  jm[bg] = 0.0
  jm[bg, 0] = 1.0  # background predicted static
  shp = mask.shape
  raw = rng.normal(size=shp + (83,)).astype(np.float32)
  raw[..., 0] = 4.0  # opaque
  pred["gaussians_raw"] = raw
  pred["merge_conf"] = rng.normal(size=shp).astype(np.float32)

  act = raw_activation(4)  # what predict.reconstruct uses

  n = int(np.prod(shp))
  times, timings = [], None
  for _ in range(repeats):
    t0 = time.perf_counter()
    rec = postprocess(pred, PostConfig(), raw_to_gaussians=act)
    times.append(time.perf_counter() - t0)
    timings = rec.timings
  return dict(
    pixels=n,
    gaussians_after_merge=rec.num_gaussians,
    parts=len(rec.parts),
    seconds_min=min(times),
    seconds_all=times,
    steps={k: round(v, 3) for k, v in timings.items()},
  )


def bench_reconstruct(cache: Path) -> dict:
  from PIL import Image

  from artsplat_jax import cli
  from artsplat_jax import model as model_lib
  from artsplat_jax.infer.predict import save_model

  ex = _eval_example(112, cache)
  tmp = Path(tempfile.mkdtemp(prefix="artsplat_bench_"))
  for s in range(2):
    (tmp / "in" / f"state{s}").mkdir(parents=True)
    for v in range(4):
      Image.fromarray((ex["images"][s, v] * 255).astype(np.uint8)).save(
        tmp / "in" / f"state{s}" / f"{v}.png"
      )
  cfg = model_lib.ModelConfig.tiny()
  ckpt = save_model(tmp / "ckpt", cfg, model_lib.init(cfg, 0)[1])
  out = {}
  for label in ("first (incl. compile)", "second"):
    t0 = time.perf_counter()
    rc = cli.main(
      [
        "reconstruct",
        str(tmp / "in"),
        "--out",
        str(tmp / "out"),
        "--checkpoint",
        str(ckpt),
        "--no-progress",
      ]
    )
    out[label] = time.perf_counter() - t0
    assert rc == 0
  t0 = time.perf_counter()
  rc = cli.main(
    [
      "reconstruct",
      str(tmp / "in"),
      "--out",
      str(tmp / "out2"),
      "--checkpoint",
      str(ckpt),
      "--no-progress",
      "--no-gifs",
    ]
  )
  out["second, no GIFs"] = time.perf_counter() - t0
  return out


def main():
  ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  ap.add_argument("--size", type=int, default=448)
  ap.add_argument("--repeats", type=int, default=3)
  ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "artsplat_bench")
  ap.add_argument("--skip-reconstruct", action="store_true")
  a = ap.parse_args()
  a.cache.mkdir(parents=True, exist_ok=True)
  post = bench_postprocess(a.size, a.repeats, a.cache)
  print(
    f"post-processing 2x4x{a.size}^2 = {post['pixels']} per-pixel Gaussians -> "
    f"{post['gaussians_after_merge']} merged, {post['parts']} parts: "
    f"best {post['seconds_min']:.2f} s of {[round(t, 2) for t in post['seconds_all']]}; "
    f"steps {post['steps']}"
  )
  if not a.skip_reconstruct:
    rec = bench_reconstruct(a.cache)
    print(
      "end-to-end `artsplat reconstruct` (tiny model, 2x4x112^2, CPU): "
      + ", ".join(f"{k} {v:.1f} s" for k, v in rec.items())
    )


if __name__ == "__main__":
  main()
