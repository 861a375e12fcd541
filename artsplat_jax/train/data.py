"""Input pipeline of the trainer: a grain dataset of training examples, sharded per process.

`config.data.kind`:
  "synthetic"  `SyntheticSource` (shapes only; smoke runs, tests, benchmarks)
  "store"      the on-disk dataset of `artsplat_jax.data` (procedural or PartNet-Mobility)
Every process reads a disjoint slice (index p::P) of the same seeded order, shuffled per epoch,
batched to `batch_size / process_count` objects. The iterator is a grain DatasetIterator whose
state is checkpointed with the model.
"""

import grain
import jax

from artsplat_jax.train.synthetic import SyntheticSource


def make_source(cfg, split: str):
  """The random-access source of `split` ("train" or "val") for data config `cfg`."""
  if cfg.kind == "synthetic":
    n = cfg.num_examples if split == "train" else max(1, cfg.get("num_val_examples", 4))
    seed = cfg.seed if split == "train" else cfg.seed + 1
    return SyntheticSource(n, cfg.states, cfg.views, cfg.height, cfg.width, cfg.max_parts,
                           seed=seed)
  if cfg.kind == "store":
    from artsplat_jax.data import pipeline  # the data package's own reader of its store
    return pipeline.make_source(cfg, split)
  raise ValueError(f"data.kind must be 'synthetic' or 'store', got {cfg.kind!r}")


def make_iterator(cfg, split: str = "train", *, process_index=None, process_count=None):
  """Infinite, checkpointable iterator of per-process batches (dicts of numpy [B_local, ...])."""
  pi = jax.process_index() if process_index is None else process_index
  pc = jax.process_count() if process_count is None else process_count
  if cfg.batch_size % pc:
    raise ValueError(f"data.batch_size {cfg.batch_size} must be divisible by the "
                     f"{pc} processes")
  src = make_source(cfg, split)
  if len(src) < pc:
    raise ValueError(f"data: split {split!r} has {len(src)} examples, fewer than {pc} processes")
  ds = grain.MapDataset.source(src)[pi::pc]
  ds = ds.shuffle(seed=cfg.seed).repeat(None) if split == "train" else ds.repeat(None)
  ds = ds.batch(cfg.batch_size // pc, drop_remainder=True)
  opts = grain.ReadOptions(num_threads=cfg.get("num_threads", 2),
                           prefetch_buffer_size=cfg.get("prefetch", 2))
  return iter(ds.to_iter_dataset(opts))
