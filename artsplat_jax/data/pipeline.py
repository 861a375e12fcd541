"""grain input pipelines: stored datasets and the on-the-fly procedural source.

An element is one object: S states of its stored ones and V views per state (App. A: S = 2 of 16,
V = 4 of 48), assembled by `example.assemble_example` into the dict of docs/INTERFACES.md;
batches stack B objects (leading [B]).

Determinism: the object order comes from a seeded shuffle (reshuffled each epoch), and each
element's states/views from grain's per-element RNG (seed + element index), so a pipeline is a
pure function of its config; the iterator's `get_state()` / `set_state()` resume it exactly
(also through `grain.checkpoint` with Orbax). Sharding: process i of n reads objects
i, i + n, ... of the split (before shuffling), so hosts never overlap.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import grain
import numpy as np

from artsplat_jax.data import build, cameras, render, resample, store
from artsplat_jax.data import joint_map as jm
from artsplat_jax.data.assets import load_object
from artsplat_jax.data.example import (  # noqa: F401  gt_part_meshes: its old import path
  assemble_example,
  gt_part_meshes,
  world_to_canonical,
)
from artsplat_jax.data.procedural import CATEGORIES, generate_object


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
  """Config of `make_dataset` / `make_procedural_dataset`.

  root: dataset root (built by `artsplat_jax.data.build`); split: train | val.
  num_states (S) / num_views (V): sampled per example. batch_size: objects per batch (0 = no
  batching: one example per element). num_epochs: None = repeat forever.
  shard_index / shard_count: None = jax.process_index() / jax.process_count().
  num_workers: grain worker processes (0 = in-process); read_threads: grain read threads.
  view_curriculum: None (views drawn uniformly) or (start_deg, ramp_steps): the views of an
    example lie within `view_spread_deg(step, ...)` of the first one (see there); the step is
    the example's position in this process's stream divided by batch_size.
  max_joints: None, or drop objects with more joints (e.g. 1: single-joint objects only).
  mixed_type_repeat: k >= 1; objects whose joints mix types (doors and drawers) are listed k
    times in the split, so they are drawn k times as often (1: as stored).
  downsample: integer factor (stored source): frames at (H/f, W/f) through
    `resample.downsample_frames`, for a cheaper low-resolution stage.
  num_target_views: stored source: T more views per state, drawn from those that are not
    inputs, as the target_* keys of `assemble_example` (canonical frame; held-out GT views for
    the rendering loss's `target_weight`). 0 = none.
  """

  root: str = ""
  split: str = "train"
  num_states: int = 2
  num_views: int = 4
  batch_size: int = 1
  seed: int = 0
  max_parts: int = jm.DEFAULT_MAX_PARTS
  num_epochs: int | None = None
  shuffle: bool = True
  shard_index: int | None = None
  shard_count: int | None = None
  num_workers: int = 0
  per_worker_buffer_size: int = 2
  read_threads: int = 2
  prefetch_buffer_size: int = 4
  drop_remainder: bool = True
  # curricula (stored source, training only; see `view_spread_deg` and `max_joints`)
  view_curriculum: tuple | None = None  # (start_deg, ramp_steps): widen the views' spread
  max_joints: int | None = None  # keep only objects with at most this many joints
  mixed_type_repeat: int = 1  # draw objects that mix joint types this many times as often
  downsample: int = 1  # stored source: frames downsampled by this factor
  num_target_views: int = 0  # stored source: held-out GT views per state (target_* keys)
  # on-the-fly source only
  image_size: int = 112
  categories: tuple = CATEGORIES
  num_objects: int = 1_000_000


def view_spread_deg(step, start_deg: float, ramp_steps: int) -> float:
  """The view-baseline curriculum: the largest angle (deg) between the optical axis of an
  example's first view and any of its other views at training step `step`. Grows linearly from
  start_deg to 180 (the whole hemisphere, i.e. no constraint) over ramp_steps steps."""
  if ramp_steps <= 0:
    return 180.0
  return float(start_deg + (180.0 - start_deg) * min(1.0, max(step, 0) / ramp_steps))


def curriculum_views(extrinsics, states, num_views, spread_deg, rng):
  """Views [S, V] of `states` whose optical axes lie within spread_deg of the first view's.

  extrinsics: [S_all, V_all, 3, 4] world w2c of the object. View 0 of the first state is drawn
  uniformly; every other view of every state is drawn (without replacement) among that state's
  views within the spread, topped up with the nearest ones where fewer qualify.
  """
  fwd = np.asarray(extrinsics, np.float64)[..., 2, :3]  # optical axes, world [S, V, 3]
  first = int(rng.integers(fwd.shape[1]))
  f0 = fwd[states[0], first]
  out = []
  for i, s in enumerate(states):
    ang = np.degrees(np.arccos(np.clip(fwd[s] @ f0, -1.0, 1.0)))
    cand = np.arange(fwd.shape[1])
    if i == 0:
      cand = cand[cand != first]
    need = num_views - 1 if i == 0 else num_views
    ok = cand[ang[cand] <= spread_deg]
    if len(ok) < need:
      ok = cand[np.argsort(ang[cand], kind="stable")[:need]]
    pick = rng.choice(ok, need, replace=False)
    out.append(np.concatenate([[first], pick]) if i == 0 else pick)
  return np.stack(out)


class SampleStoredExample(grain.transforms.RandomMap):
  """object index -> one example: S random states of its stored ones, V random views each.

  With `view_curriculum` = (start_deg, ramp_steps) the element is (position, object index) and
  the views follow `curriculum_views` at step position // batch_size.
  """

  def __init__(
    self,
    root,
    names,
    num_states,
    num_views,
    max_parts,
    view_curriculum=None,
    batch_size=1,
    downsample=1,
    num_target_views=0,
  ):
    self.root = str(root)
    self.names = list(names)
    self.S, self.V, self.max_parts = num_states, num_views, max_parts
    self.view_curriculum = None if view_curriculum is None else tuple(view_curriculum)
    self.batch_size = max(1, int(batch_size))
    self.downsample = int(downsample)
    self.T = int(num_target_views)
    self._records = {}

  def record(self, index) -> store.ObjectRecord:
    name = self.names[index]
    if name not in self._records:
      self._records[name] = store.ObjectRecord(self.root, name)
    return self._records[name]

  def random_map(self, element, rng: np.random.Generator):
    position, index = element if self.view_curriculum is not None else (None, element)
    rec = self.record(int(index))
    if rec.num_states < self.S or rec.num_views < self.V + self.T:
      raise ValueError(
        f"{rec.name}: has {rec.num_states} states x {rec.num_views} views, "
        f"cannot sample S={self.S}, V={self.V}" + (f" + {self.T} target views" if self.T else "")
      )
    st = rng.choice(rec.num_states, self.S, replace=False)
    if self.view_curriculum is None:
      views = np.stack([rng.choice(rec.num_views, self.V, replace=False) for _ in st])
    else:
      spread = view_spread_deg(int(position) // self.batch_size, *self.view_curriculum)
      views = curriculum_views(rec.extrinsics, st, self.V, spread, rng)
    targets = None
    if self.T:  # held-out views of each state: any of its views that is not an input
      targets = np.stack(
        [
          rng.choice(np.setdiff1d(np.arange(rec.num_views), v), self.T, replace=False)
          for v in views
        ]
      )
    return stored_example(
      rec,
      st,
      views,
      self.max_parts,
      object_index=int(index),
      targets=targets,
      downsample=self.downsample,
    )

  def __getstate__(self):
    d = dict(self.__dict__)
    d["_records"] = {}
    return d


def _read(rec, states, views, downsample):
  f = rec.read_frames(states, views)
  if downsample != 1:
    f["rgb"], f["depth"], f["part"], f["intrinsics"] = resample.downsample_frames(
      f["rgb"], f["depth"], f["part"], f["intrinsics"], downsample
    )
  return f


def stored_example(
  rec: store.ObjectRecord,
  states,
  views,
  max_parts=jm.DEFAULT_MAX_PARTS,
  object_index=0,
  targets=None,
  downsample: int = 1,
) -> dict:
  """Example from stored frames states [S] x views [S, V] (+ optional target views [S, T]),
  optionally downsampled by an integer factor (`resample.downsample_frames`)."""
  f = _read(rec, states, views, downsample)
  types, axes, pivots, values, s = rec.joints()
  tg = None
  if targets is not None:
    t = _read(rec, states, targets, downsample)
    tg = dict(
      rgb=t["rgb"], depth=t["depth"], part=t["part"], extri=t["extrinsics"], K=t["intrinsics"]
    )
  return assemble_example(
    f["rgb"],
    f["depth"],
    f["part"],
    f["extrinsics"],
    f["intrinsics"],
    types,
    axes,
    pivots,
    values[states],
    s[states],
    max_parts=max_parts,
    object_index=object_index,
    targets=tg,
  )


def _shard(cfg):
  if cfg.shard_index is None or cfg.shard_count is None:
    import jax

    return jax.process_index(), jax.process_count()
  if not 0 <= cfg.shard_index < cfg.shard_count:
    raise ValueError(f"PipelineConfig: shard_index {cfg.shard_index} not in [0, {cfg.shard_count})")
  return cfg.shard_index, cfg.shard_count


def _with_position(k, x):
  return k, x


def _finish(
  ds: grain.MapDataset, cfg, transform, *, with_position: bool = False
) -> grain.IterDataset:
  i, n = _shard(cfg)
  ds = ds[i::n]
  if len(ds) == 0:
    raise ValueError(f"pipeline: shard {i}/{n} of split {cfg.split!r} is empty")
  if cfg.shuffle:
    ds = ds.shuffle(seed=cfg.seed)
  ds = ds.repeat(cfg.num_epochs)
  if with_position:  # (position in the stream, element): what a curriculum is a function of
    ds = ds.map_with_index(_with_position)
  ds = ds.random_map(transform, seed=cfg.seed)
  if cfg.batch_size:
    ds = ds.batch(cfg.batch_size, drop_remainder=cfg.drop_remainder)
  it = ds.to_iter_dataset(
    grain.ReadOptions(num_threads=cfg.read_threads, prefetch_buffer_size=cfg.prefetch_buffer_size)
  )
  if cfg.num_workers > 0:
    it = it.mp_prefetch(
      grain.MultiprocessingOptions(
        num_workers=cfg.num_workers, per_worker_buffer_size=cfg.per_worker_buffer_size
      )
    )
  return it


def make_dataset(cfg: PipelineConfig) -> grain.IterDataset:
  """grain IterDataset of (batched) examples from a stored dataset split.

  `iter(ds)` gives a checkpointable iterator (get_state / set_state). Worker processes
  (num_workers > 0) are spawned: call from under `if __name__ == "__main__":`.
  """
  if cfg.num_states < 1 or cfg.num_views < 1:
    raise ValueError(
      f"PipelineConfig: num_states and num_views must be >= 1, got "
      f"{cfg.num_states}, {cfg.num_views}"
    )
  if cfg.num_target_views < 0:
    raise ValueError(f"PipelineConfig: num_target_views must be >= 0, got {cfg.num_target_views}")
  man = store.read_manifest(cfg.root)
  if cfg.split not in man["splits"]:
    raise ValueError(f"make_dataset: split {cfg.split!r} not in {list(man['splits'])}")
  names = man["splits"][cfg.split]
  if not names:
    raise ValueError(f"make_dataset: split {cfg.split!r} of {cfg.root} is empty")
  if cfg.max_joints is not None:
    names = [n for n in names if num_joints(cfg.root, n) <= cfg.max_joints]
    if not names:
      raise ValueError(
        f"make_dataset: no object of split {cfg.split!r} in {cfg.root} has at "
        f"most max_joints={cfg.max_joints} joints"
      )
  if int(cfg.mixed_type_repeat) < 1:
    raise ValueError(f"PipelineConfig: mixed_type_repeat must be >= 1, got {cfg.mixed_type_repeat}")
  if cfg.mixed_type_repeat > 1:
    # listed again after the split (not interleaved): the shuffle spreads the copies
    mixed = [n for n in names if len(set(joint_types(cfg.root, n))) > 1]
    names = names + mixed * (int(cfg.mixed_type_repeat) - 1)
  if cfg.view_curriculum is not None and len(cfg.view_curriculum) != 2:
    raise ValueError(
      f"PipelineConfig: view_curriculum must be (start_deg, ramp_steps), got "
      f"{cfg.view_curriculum!r}"
    )
  tf = SampleStoredExample(
    cfg.root,
    names,
    cfg.num_states,
    cfg.num_views,
    cfg.max_parts,
    cfg.view_curriculum,
    cfg.batch_size,
    cfg.downsample,
    cfg.num_target_views,
  )
  return _finish(
    grain.MapDataset.range(len(names)), cfg, tf, with_position=cfg.view_curriculum is not None
  )


def joint_types(root, name) -> list:
  """Joint types (1 revolute, 2 prismatic) of stored object `name`'s joints (its meta.json)."""
  return list(store.ObjectRecord(root, name).meta["joints"]["types"])


def num_joints(root, name) -> int:
  """Number of joints of stored object `name` (from its meta.json)."""
  return len(joint_types(root, name))


# ---------------------------------------------------------------------------------------------
# Evaluation layout (held-out objects): 2 states x (4 input + 12 target) views.


def load_eval_example(
  root, which, split: str = "test", max_parts: int = jm.DEFAULT_MAX_PARTS
) -> dict:
  """Eval example of held-out object `which` (index into the split or name).

  Inputs: `images` etc. [2, 4, ...]; targets: target_images [2, 12, H, W, 3],
  target_extrinsics [2, 12, 3, 4], target_intrinsics, target_depth, target_part, all in the
  inputs' canonical frame. Extra keys: object_dir (str, the URDF folder for GT meshes),
  object_name (str), world_to_canonical [4, 4] (normalized object frame -> canonical),
  center [3], scale (object frame -> normalized: (x - center) * scale), eval_states [2, J].
  """
  man = store.read_manifest(root)
  names = man["splits"][split]
  name = names[which] if isinstance(which, (int, np.integer)) else which
  rec = store.ObjectRecord(root, name)
  if rec.meta["layout"] != build.EVAL:
    raise ValueError(f"load_eval_example: {name} has layout {rec.meta['layout']!r}, not 'eval'")
  n_in = rec.meta["num_input_views"]
  S, V = rec.num_states, rec.num_views
  views = np.tile(np.arange(n_in), (S, 1))
  targets = np.tile(np.arange(n_in, V), (S, 1))
  ex = stored_example(rec, np.arange(S), views, max_parts, names.index(name), targets)
  ex.update(
    object_dir=str(rec.object_dir()),
    object_name=name,
    world_to_canonical=world_to_canonical(rec.extrinsics[0, 0], ex["rbar"]),
    center=np.asarray(rec.meta["center"]),
    scale=float(rec.meta["scale"]),
    eval_states=rec.joints()[4],
  )
  return ex


# ---------------------------------------------------------------------------------------------
# On-the-fly procedural source: unlimited objects, rendered inside the pipeline, no disk cache.


class RenderProceduralExample(grain.transforms.RandomMap):
  """object index -> generate (category, seed) -> render S states x V views -> example."""

  def __init__(self, categories, size, num_states, num_views, max_parts, seed):
    self.categories = tuple(categories)
    self.size, self.S, self.V, self.max_parts, self.seed = (
      size,
      num_states,
      num_views,
      max_parts,
      seed,
    )

  def random_map(self, index, rng: np.random.Generator):
    index = int(index)
    cat = self.categories[index % len(self.categories)]
    # One private folder per call: grain runs this map on several threads, and a folder shared
    # through `self` raced (two threads could each create one; the one overwritten was
    # garbage-collected, deleting its files under the other thread's writer).
    with tempfile.TemporaryDirectory(prefix="artsplat_proc_") as tmp:
      folder = Path(tmp) / f"o{index}"
      generate_object(cat, self.seed * 1_000_003 + index, folder)
      obj = load_object(folder)
      plan = build.plan_object(obj, build.TRAIN, f"otf{self.seed}/{index}")
      st = rng.choice(len(plan["states"]), self.S, replace=False)
      H = W = self.size
      K = cameras.intrinsics(H, W, plan["fov"])
      fr = {k: [] for k in ("rgb", "depth", "part")}
      ext = []
      for s in st:
        vs = rng.choice(plan["extrinsics"].shape[1], self.V, replace=False)
        scene = render.build_scene(obj, plan["states"][s], plan["center"], plan["scale"])
        out = render.raycast_views(scene, None, plan["extrinsics"][s, vs], K, H, W)
        for k in fr:
          fr[k].append(out[k])
        ext.append(plan["extrinsics"][s, vs])
      meta = build.joint_meta(obj, plan)
    j = meta["joints"]
    J = len(j["types"])
    vals = np.asarray(meta["values"], np.float64).reshape(-1, J)
    return assemble_example(
      np.stack(fr["rgb"]),
      np.stack(fr["depth"]),
      np.stack(fr["part"]),
      np.stack(ext),
      np.broadcast_to(K, (self.S, self.V, 3, 3)),
      np.asarray(j["types"]),
      np.asarray(j["axes"]).reshape(J, 3),
      np.asarray(j["pivots"]).reshape(J, 3),
      vals[st],
      plan["states"][st],
      max_parts=self.max_parts,
      object_index=index,
    )


def make_procedural_dataset(cfg: PipelineConfig) -> grain.IterDataset:
  """Like `make_dataset`, but objects are generated and rendered on the fly (cfg.num_objects
  distinct objects, categories cycled, cfg.image_size square images; no disk cache)."""
  if cfg.image_size % 14:
    raise ValueError(
      f"make_procedural_dataset: image_size must be a multiple of 14, got {cfg.image_size}"
    )
  if (
    cfg.view_curriculum is not None
    or cfg.max_joints is not None
    or cfg.downsample != 1
    or cfg.num_target_views
    or cfg.mixed_type_repeat != 1
  ):
    raise ValueError(
      "make_procedural_dataset: view_curriculum / max_joints / mixed_type_repeat / downsample / "
      "num_target_views apply to stored datasets only (data.kind='store'; image_size sets the size here)"
    )
  tf = RenderProceduralExample(
    cfg.categories, cfg.image_size, cfg.num_states, cfg.num_views, cfg.max_parts, cfg.seed
  )
  return _finish(grain.MapDataset.range(cfg.num_objects), cfg, tf)
