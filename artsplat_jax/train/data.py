"""Input pipeline of the trainer: checkpointable grain iterators of per-process batches.

`config.data.kind`:
  "store"       a dataset built by `artsplat_jax.data.build` at `data.root` (procedural or
                PartNet-Mobility), read by `artsplat_jax.data.pipeline.make_dataset`
  "procedural"  objects generated and rendered on the fly (`make_procedural_dataset`)
  "synthetic"   `SyntheticSource`: right shapes, no 3D meaning (smoke runs, tests, benchmarks)
Each process reads a disjoint shard (objects p, p+P, ...) and batches `batch_size / P` objects;
the iterator's state goes into every checkpoint.
"""

import grain
import jax

from artsplat_jax.train.synthetic import SyntheticSource


def _local_batch(cfg, pc):
  if cfg.batch_size % pc:
    raise ValueError(f"data.batch_size {cfg.batch_size} must be divisible by the {pc} processes")
  return cfg.batch_size // pc


def make_iterator(cfg, split: str = "train", *, process_index=None, process_count=None):
  """Infinite iterator of per-process batches (dicts of numpy [B_local, ...]) for `split`
  ("train" or "val"); get_state()/set_state() resume it exactly."""
  pi = jax.process_index() if process_index is None else process_index
  pc = jax.process_count() if process_count is None else process_count
  local = _local_batch(cfg, pc)
  if cfg.kind in ("store", "procedural"):
    from artsplat_jax.data import pipeline

    pcfg = pipeline.PipelineConfig(
      root=cfg.root,
      split=split,
      num_states=cfg.states,
      num_views=cfg.views,
      batch_size=local,
      seed=cfg.seed if split == "train" else cfg.seed + 1,
      max_parts=cfg.max_parts,
      shuffle=split == "train",
      shard_index=pi,
      shard_count=pc,
      num_workers=cfg.num_workers,
      read_threads=cfg.num_threads,
      prefetch_buffer_size=cfg.prefetch,
      image_size=cfg.height,
      num_objects=cfg.num_examples if split == "train" else cfg.num_val_examples,
      # curricula shape the training stream only: validation measures the real task
      view_curriculum=(
        tuple(cfg.get("view_curriculum"))
        if split == "train" and cfg.get("view_curriculum") is not None
        else None
      ),
      max_joints=cfg.get("max_joints") if split == "train" else None,
      downsample=cfg.get("downsample", 1),
    )
    if cfg.kind == "procedural" and cfg.height != cfg.width:
      raise ValueError("data.kind='procedural' renders square images: set height == width")
    make = pipeline.make_dataset if cfg.kind == "store" else pipeline.make_procedural_dataset
    return iter(make(pcfg))
  if cfg.kind != "synthetic":
    raise ValueError(f"data.kind must be 'store', 'procedural' or 'synthetic', got {cfg.kind!r}")
  n = cfg.num_examples if split == "train" else max(1, cfg.num_val_examples)
  src = SyntheticSource(
    n,
    cfg.states,
    cfg.views,
    cfg.height,
    cfg.width,
    cfg.max_parts,
    seed=cfg.seed if split == "train" else cfg.seed + 1,
  )
  if len(src) < pc:
    raise ValueError(f"data: split {split!r} has {len(src)} examples, fewer than {pc} processes")
  ds = grain.MapDataset.source(src)[pi::pc]
  ds = ds.shuffle(seed=cfg.seed).repeat(None) if split == "train" else ds.repeat(None)
  ds = ds.batch(local, drop_remainder=True)
  opts = grain.ReadOptions(num_threads=cfg.num_threads, prefetch_buffer_size=cfg.prefetch)
  return iter(ds.to_iter_dataset(opts))
