"""Dataset builder CLI: objects (procedural and/or PartNet-Mobility) -> rendered frame records.

    python -m artsplat_jax.data.build --out /work/data_cache/proc112 --size 112 \
        --train 300 --val 20 --test 40 --workers 2
    # later: 1700 more train objects in the same store (the existing 360 are kept as they are)
    python -m artsplat_jax.data.build --out /work/data_cache/proc112 --size 112 \
        --train 300 --val 20 --test 40 --train-extra 1700 --workers 2
    # and then 400 more of the categories whose objects mix drawers and doors
    python -m artsplat_jax.data.build --out /work/data_cache/proc112 --size 112 \
        --train 300 --val 20 --test 40 --train-extra 1700 \
        --train-more 400:cabinet,oven,refrigerator --workers 2

Splits are by object. train/val objects get the training layout (App. A: `--states` states x
`--views` views, default 16 x 48); test objects the evaluation layout (App. C: 2 states x
(4 input + 12 target) views). Resume: objects already complete under out/objects/ are skipped.
A broken object is skipped and listed in out/errors.json with its error; the build goes on.
The manifest lists only complete objects. Everything is deterministic in --seed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing as mp
import sys
import time
import traceback
from pathlib import Path

import numpy as np
from tqdm import tqdm

from artsplat_jax import io_json
from artsplat_jax.data import antialias, cameras, render, states, store
from artsplat_jax.data.assets import load_object
from artsplat_jax.data.procedural import CATEGORIES, generate_object
from artsplat_jax.geometry.joints import LENGTH_TYPES

TRAIN, EVAL = "train", "eval"
NUM_EVAL_INPUT = 4


def _rng(*keys) -> np.random.Generator:
  """A generator seeded by a stable hash of keys (strings / ints), independent of process."""
  h = hashlib.sha256("/".join(map(str, keys)).encode()).digest()
  return np.random.default_rng(int.from_bytes(h[:8], "little"))


def plan_object(obj, layout: str, seed, *, num_states=16, num_views=48, fov_range=(40.0, 55.0)):
  """Articulation states and cameras of one object (world = normalized object frame).

  Returns dict(states [S, J], extrinsics [S, V, 3, 4], fov (deg), center [3], scale, radius
  (bounding sphere over the states), distance (mean camera distance)): train layout S = num_states (stratified), V = num_views drawn from the 48-view layout
  (all 48 by default); eval layout S = 2, V = 16 (4 input, then 12 target views).
  """
  rng = _rng("plan", obj.name, seed, layout)
  J = len(obj.joints)
  center, scale = render.normalization(obj)
  if layout == TRAIN:
    st = states.training_states(rng, J, num_states)
  elif layout == EVAL:
    st = states.eval_states(rng, J)
  else:
    raise ValueError(f"plan_object: layout must be {TRAIN!r} or {EVAL!r}, got {layout!r}")
  fov = float(rng.uniform(*fov_range))
  angles = []
  for _ in range(len(st)):  # cameras are jittered independently per state
    if layout == TRAIN:
      e, a = cameras.layout_angles(rng, cameras.TRAIN_LAYERS)
      if num_views < len(e):
        keep = np.sort(rng.choice(len(e), num_views, replace=False))
        e, a = e[keep], a[keep]
    else:
      e, a = cameras.layout_angles(rng, (cameras.EVAL_INPUT_LAYER, cameras.EVAL_TARGET_LAYER))
    angles.append((e, a))
  # Each camera sits on its view ray at the distance where the object, in that view's state,
  # just fills the frame (never cut off): the object fills the view at every elevation.
  ext, dists, radius = [], [], 0.0
  for s, (e, a) in zip(st, angles):
    pts = (np.concatenate(obj.piece_vertices_at(s)) - center) * scale
    radius = max(radius, float(np.linalg.norm(pts, axis=-1).max()))
    d = cameras.fit_distance(pts, e, a, fov)
    ext.append(cameras.look_at(e, a, d))
    dists.append(d)
  dist = float(np.mean(dists))
  return dict(
    states=st,
    extrinsics=np.stack(ext),
    fov=fov,
    center=center,
    scale=scale,
    radius=radius,
    distance=dist,
  )


def joint_meta(obj, plan) -> dict:
  """Joints and per-state values in the normalized frame (JSON-ready)."""
  c, sc = plan["center"], plan["scale"]
  types = [int(j.type) for j in obj.joints]
  vals = (
    np.stack([obj.joint_values(s) for s in plan["states"]])
    if obj.joints
    else np.zeros((len(plan["states"]), 0))
  )
  vals = vals * np.where(np.isin(types, LENGTH_TYPES), sc, 1.0)[None] if types else vals
  return dict(
    joints=dict(
      names=[j.name for j in obj.joints],
      types=types,
      axes=[j.axis.tolist() for j in obj.joints],
      pivots=[((j.pivot - c) * sc).tolist() for j in obj.joints],
      lower=[j.lower for j in obj.joints],
      upper=[j.upper for j in obj.joints],
      child_links=[j.child_link for j in obj.joints],
    ),
    values=vals.tolist(),
    states=np.asarray(plan["states"]).tolist(),
  )


def build_object(job: dict) -> dict:
  """Build one object record (job from `make_jobs`). Returns dict(name, ok, error, seconds)."""
  t0 = time.time()
  root = Path(job["root"])
  name = job["name"]
  try:
    if job["source"] == "procedural":
      folder = root / "assets" / name
      if not (folder / "mobility.urdf").is_file():
        generate_object(job["category"], job["seed"], folder)
      object_dir = str(Path("assets") / name)
    else:
      folder = Path(job["folder"])
      object_dir = str(folder.resolve())
    obj = load_object(folder)
    if len(obj.joints) > job["max_joints"]:
      raise ValueError(f"object {name}: {len(obj.joints)} joints > max_joints {job['max_joints']}")
    H = W = job["size"]
    plan = plan_object(
      obj, job["layout"], job["seed"], num_states=job["states"], num_views=job["views"]
    )
    K = cameras.intrinsics(H, W, plan["fov"])
    S, V = plan["extrinsics"].shape[:2]
    meta = dict(
      split=job["split"],
      layout=job["layout"],
      source=job["source"],
      category=job.get("category"),
      seed=job["seed"],
      object_dir=object_dir,
      height=H,
      width=W,
      fov=plan["fov"],
      center=plan["center"].tolist(),
      scale=plan["scale"],
      radius=plan["radius"],
      camera_distance=plan["distance"],
      num_input_views=NUM_EVAL_INPUT if job["layout"] == EVAL else V,
      locked_joints=obj.locked,
      supersample=job.get("supersample", 1),
      **joint_meta(obj, plan),
    )
    w = store.ObjectWriter(root, name, meta, plan["extrinsics"], np.broadcast_to(K, (S, V, 3, 3)))
    for s in range(S):  # one scene (and BVH) per state
      scene = render.build_scene(obj, plan["states"][s], plan["center"], plan["scale"])
      if job.get("supersample", 1) > 1:  # k x k rays per pixel (depth/part: centre ray)
        out = antialias.raycast_views_aa(
          scene, None, plan["extrinsics"][s], K, H, W, job["supersample"]
        )
      else:  # all views of the state cast in one batch
        out = render.raycast_views(scene, None, plan["extrinsics"][s], K, H, W)
      w.add_views(s, out["rgb"], out["depth"], out["part"])
    w.close()
    return dict(name=name, ok=True, error=None, seconds=time.time() - t0)
  except Exception as e:  # one broken object must not stop the build
    return dict(
      name=name,
      ok=False,
      error=f"{type(e).__name__}: {e}",
      trace=traceback.format_exc(limit=4),
      seconds=time.time() - t0,
    )


def _categories(text: str | None, flag: str) -> list[str]:
  """A comma list of procedural categories (None: all of them); unknown names are an error."""
  cats = [c.strip() for c in text.split(",") if c.strip()] if text else list(CATEGORIES)
  for c in cats:
    if c not in CATEGORIES:
      raise ValueError(f"build: unknown category {c!r} in {flag}; choose from {CATEGORIES}")
  if not cats:
    raise ValueError(f"build: {flag} names no category")
  return cats


def _train_more(text: str) -> tuple[int, list[str]]:
  """argparse type of --train-more: 'N:cat1,cat2' -> (N, [cat1, cat2])."""
  n, sep, cats = text.partition(":")
  try:
    if not sep or not cats.strip() or int(n) < 0:
      raise ValueError
    return int(n), _categories(cats, f"--train-more {text}")
  except ValueError as e:
    detail = f" ({e})" if str(e) else ""
    raise argparse.ArgumentTypeError(
      f"expected N:CATEGORIES, e.g. 400:cabinet,oven,refrigerator; got {text!r}{detail}"
    ) from None


def make_jobs(args) -> list[dict]:
  """The build's object list: procedural objects (balanced over categories) and PM folders."""
  common = dict(
    root=str(args.out),
    size=args.size,
    states=args.states,
    views=args.views,
    max_joints=args.max_joints,
    supersample=args.supersample,
  )
  jobs = []
  cats = _categories(args.categories, "--categories")
  offset = 0
  # --train-extra objects take the global indices after the test split's, and each --train-more
  # block the indices after those, so a store grows its train split in place (resume) while
  # every existing object, val and test included, keeps its name, seed and cameras.
  blocks = [
    ("train", args.train, cats),
    ("val", args.val, cats),
    ("test", args.test, cats),
    ("train", args.train_extra, cats),
  ]
  blocks += [("train", n, more) for n, more in (args.train_more or [])]
  for split, n, block_cats in blocks:
    for i in range(n):
      gi = offset + i  # global index: disjoint seeds across splits
      cat = block_cats[gi % len(block_cats)]
      seed = args.seed * 1_000_003 + gi
      jobs.append(
        dict(
          common,
          name=f"proc_{cat}_{seed:07d}",
          split=split,
          source="procedural",
          category=cat,
          seed=seed,
          layout=EVAL if split == "test" else TRAIN,
        )
      )
    offset += n
  if args.pm_root:
    pm = Path(args.pm_root)
    folders = sorted(p.parent for p in pm.glob("*/mobility.urdf"))
    if not folders:
      raise ValueError(f"build: no */mobility.urdf under --pm-root {pm}")
    for f in folders:
      u = (
        int.from_bytes(hashlib.sha256(f"{args.seed}/{f.name}".encode()).digest()[:4], "little")
        / 2**32
      )
      split = (
        "test"
        if u < args.pm_test_fraction
        else ("val" if u < args.pm_test_fraction + args.pm_val_fraction else "train")
      )
      jobs.append(
        dict(
          common,
          name=f"pm_{f.name}",
          split=split,
          source="partnet_mobility",
          folder=str(f),
          category=None,
          seed=args.seed,
          layout=EVAL if split == "test" else TRAIN,
        )
      )
  return jobs


def _write_manifest(root, jobs, args) -> dict:
  """manifest.json listing the complete objects of each split (in job order)."""
  manifest = dict(
    version=store.VERSION,
    image_size=[args.size, args.size],
    splits={s: [] for s in ("train", "val", "test")},
    objects={},
    config={k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
  )
  for j in jobs:
    if store.is_complete(root, j["name"]):
      manifest["splits"][j["split"]].append(j["name"])
      manifest["objects"][j["name"]] = dict(
        split=j["split"], layout=j["layout"], source=j["source"], category=j.get("category")
      )
  store.write_manifest(root, manifest)
  return manifest


def build_parser() -> argparse.ArgumentParser:
  """The builder's argument parser (`parse_args` adds the checks that need the values)."""
  p = argparse.ArgumentParser(prog="artsplat data", description=__doc__.split("\n\n")[0])
  p.add_argument("--out", required=True, type=Path, help="dataset root")
  p.add_argument("--train", type=int, default=0, help="procedural train objects")
  p.add_argument("--val", type=int, default=0, help="procedural val objects")
  p.add_argument("--test", type=int, default=0, help="procedural test (eval-layout) objects")
  p.add_argument("--pm-root", default=None, help="folder of PartNet-Mobility object folders")
  p.add_argument("--pm-test-fraction", type=float, default=0.15)
  p.add_argument("--pm-val-fraction", type=float, default=0.05)
  p.add_argument("--categories", default=None, help="comma list (default: all)")
  p.add_argument(
    "--size", type=int, default=112, help="image height = width (a multiple of 14 for the model)"
  )
  p.add_argument("--states", type=int, default=16, help="states per train-layout object")
  p.add_argument("--views", type=int, default=48, help="views per state (<= 48)")
  p.add_argument("--max-joints", type=int, default=7)
  p.add_argument("--workers", type=int, default=max(1, mp.cpu_count()))
  p.add_argument("--seed", type=int, default=0)
  p.add_argument(
    "--train-extra",
    type=int,
    default=0,
    help="more train objects after the test split's indices: grows an existing store's train "
    "split (same --train/--val/--test/--seed) without changing any existing object",
  )
  p.add_argument(
    "--train-more",
    type=_train_more,
    action="append",
    metavar="N:CATEGORIES",
    help="N more train objects of these procedural categories (comma list), after the "
    "--train-extra indices; repeatable, the blocks follow one another in the order given "
    "(e.g. 400:cabinet,oven,refrigerator for more objects that mix joint types)",
  )
  p.add_argument("--no-progress", action="store_true")
  p.add_argument(
    "--supersample",
    type=int,
    default=1,
    help="k: k x k box-filtered rays per pixel for rgb (antialiased GT); depth and "
    "part labels stay those of the pixel-centre ray (odd k)",
  )
  p.add_argument(
    "--splits",
    default=None,
    help="comma list: build only these splits of the object list (names, seeds "
    "and cameras stay those of the full --train/--val/--test list)",
  )
  return p


def parse_args(argv=None):
  p = build_parser()
  a = p.parse_args(argv)
  anc = a.out
  while not anc.exists() and anc != anc.parent:
    anc = anc.parent
  if anc.exists() and not anc.is_dir():  # checked before any work (mkdir would fail later)
    p.error(f"--out {a.out}: {anc} is a file, not a folder; give a folder path")
  if a.size <= 0:
    p.error(f"--size must be positive, got {a.size}")
  if a.size % 14:
    print(
      f"[build] warning: --size {a.size} is not a multiple of 14; the model's pipeline "
      f"(assemble_example) will refuse these frames",
      file=sys.stderr,
    )
  if not 1 <= a.views <= 48:
    p.error(f"--views must be in [1, 48], got {a.views}")
  if a.states < 2:
    p.error(f"--states must be >= 2, got {a.states}")
  if a.supersample < 1:
    p.error(f"--supersample must be >= 1, got {a.supersample}")
  return a


def main(argv=None) -> int:
  """Build (or resume) a dataset; returns the number of failed objects (0 = success)."""
  args = parse_args(argv)
  root = args.out
  (root / "objects").mkdir(parents=True, exist_ok=True)
  jobs = make_jobs(args)
  if args.splits:
    jobs = [j for j in jobs if j["split"] in args.splits.split(",")]
  todo = [j for j in jobs if not store.is_complete(root, j["name"])]
  # cheap eval-layout test objects first, then val, then train: a partial build is usable
  todo.sort(key=lambda j: {"test": 0, "val": 1}.get(j["split"], 2))
  print(
    f"[build] {len(jobs)} objects, {len(jobs) - len(todo)} already done, {len(todo)} to build "
    f"-> {root}",
    flush=True,
  )
  errors = {}
  ep = root / "errors.json"
  if ep.is_file():
    errors = {k: v for k, v in json.loads(ep.read_text()).items() if k in {j["name"] for j in todo}}
  bar = tqdm(total=len(todo), disable=args.no_progress, desc="objects", unit="obj")

  def record(res):
    if res["ok"]:
      errors.pop(res["name"], None)
    else:
      errors[res["name"]] = dict(error=res["error"], trace=res.get("trace"))
      tqdm.write(f"[build] FAILED {res['name']}: {res['error']}")
    bar.update(1)
    bar.set_postfix(failed=len(errors))

  if args.workers <= 1:
    for j in todo:
      record(build_object(j))
  else:
    with mp.get_context("spawn").Pool(args.workers) as pool:
      for res in pool.imap_unordered(build_object, todo):
        record(res)
        if bar.n % 20 == 0:  # partial results are usable while the build runs
          io_json.write(ep, errors)
          _write_manifest(root, jobs, args)
  bar.close()
  io_json.write(ep, errors)
  manifest = _write_manifest(root, jobs, args)
  print(
    "[build] done: "
    + ", ".join(f"{k} {len(v)}" for k, v in manifest["splits"].items())
    + (f"; {len(errors)} failed (see {ep})" if errors else "; none failed"),
    flush=True,
  )
  return len(errors)


if __name__ == "__main__":
  sys.exit(1 if main() else 0)
