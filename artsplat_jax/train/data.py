"""Input pipeline of the trainer: checkpointable grain iterators of per-process batches.

`config.data.kind`:
  "store"       a dataset built by `artsplat_jax.data.build` at `data.root` (procedural or
                PartNet-Mobility), read by `artsplat_jax.data.pipeline.make_dataset`
  "procedural"  objects generated and rendered on the fly (`make_procedural_dataset`)
  "synthetic"   `SyntheticSource`: right shapes, no 3D meaning (smoke runs, tests, benchmarks)
Each process reads a disjoint shard (objects p, p+P, ...) and batches `batch_size / P` objects;
the iterator's state goes into every checkpoint.
"""

import dataclasses

import grain
import jax

from artsplat_jax.train.synthetic import SyntheticSource

# config.data keys whose PipelineConfig field has another name (the pipeline's own names, the
# config's kept for the command line: `--config.data.views=...`). Every other key that names a
# PipelineConfig field is copied as it is.
CONFIG_TO_PIPELINE = dict(
  states="num_states",
  views="num_views",
  num_threads="read_threads",
  prefetch="prefetch_buffer_size",
  height="image_size",  # the on-the-fly source renders square images (width checked below)
)
# config.data keys the pipeline does not take: the trainer's own, or set per split / process
# by `make_iterator` (num_examples / num_val_examples -> num_objects).
TRAINER_ONLY = ("kind", "width", "num_examples", "num_val_examples")


def pipeline_config(cfg, **per_split):
  """PipelineConfig from the ConfigDict `config.data` by one mapping: each key as itself or
  renamed by CONFIG_TO_PIPELINE, then `per_split` (split, batch_size, seed, shards, ...) on top.
  A key that is neither a field nor in TRAINER_ONLY is a ValueError (no knob is dropped)."""
  from artsplat_jax.data import pipeline

  fields = {f.name for f in dataclasses.fields(pipeline.PipelineConfig)}
  kw = {}
  for key, value in cfg.items():
    name = CONFIG_TO_PIPELINE.get(key, key)
    if name in fields:
      kw[name] = value
    elif key not in TRAINER_ONLY:
      raise ValueError(
        f"config.data.{key} reaches no PipelineConfig field: add it there, to "
        "train.data.CONFIG_TO_PIPELINE or to TRAINER_ONLY"
      )
  unknown = sorted(set(per_split) - fields)
  if unknown:
    raise ValueError(f"pipeline_config: {unknown} are not PipelineConfig fields")
  return pipeline.PipelineConfig(**{**kw, **per_split})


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

    train = split == "train"
    pcfg = pipeline_config(
      cfg,
      split=split,
      batch_size=local,
      seed=cfg.seed if train else cfg.seed + 1,
      shuffle=train,
      shard_index=pi,
      shard_count=pc,
      num_objects=cfg.num_examples if train else cfg.num_val_examples,
      # curricula shape the training stream only: validation measures the real task
      view_curriculum=(
        tuple(cfg.get("view_curriculum"))
        if train and cfg.get("view_curriculum") is not None
        else None
      ),
      max_joints=cfg.get("max_joints") if train else None,
      mixed_type_repeat=int(cfg.get("mixed_type_repeat", 1)) if train else 1,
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
