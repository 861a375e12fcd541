"""Inference checkpoint folders: the one place that reads and writes parameter files.

A checkpoint is a folder in one of two formats (`is_orbax_format` tells them apart):
  * model_config.json + params/  an orbax checkpoint of the parameters (`save_params` /
    `load_params`; what `artsplat convert-weights` writes), or
  * config.json + params.npz     the ModelConfig fields (JSON) and one array per parameter keyed
    by its '/'-joined path (`model.flat_params`), written by `save_npz` (no orbax needed; what
    `python -m artsplat_jax.train.export` and `infer.predict.save_model` write).
Next to either, `VERSION.json` (`write_version`) may record where the parameters came from.
The bundled tiny checkpoint lives in `artsplat_jax/assets/tiny/` (`DEFAULT_CHECKPOINT`).

`infer.predict` (load_model, read_config, save_model) and `model.weights` (save_params,
load_params, load_config) call these; nothing else opens parameter files.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
import zlib
from pathlib import Path
from typing import Optional

import jax
import numpy as np
from flax import nnx

from artsplat_jax import io_json
from artsplat_jax.model.artsplat import abstract_init, flat_params, init, param_path
from artsplat_jax.model.config import ModelConfig

__all__ = [
  "DEFAULT_CHECKPOINT",
  "VERSION_FILE",
  "MissingCheckpointError",
  "CorruptCheckpointError",
  "is_orbax_format",
  "read_config",
  "load_checkpoint",
  "save_npz",
  "load_npz",
  "save_params",
  "load_params",
  "load_config",
  "write_version",
]

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "assets" / "tiny"
VERSION_FILE = "VERSION.json"


class MissingCheckpointError(FileNotFoundError):
  """The checkpoint folder (or one of its files) does not exist."""


class CorruptCheckpointError(ValueError):
  """A checkpoint file exists but cannot be read (truncated, not JSON, ...)."""


_REDO = (
  "re-export the checkpoint (python -m artsplat_jax.train.export ...) or copy it again; "
  "the bundled one is restored by reinstalling artsplat-jax"
)

# What numpy / zipfile raise for a truncated or damaged .npz (while opening or reading).
_NPZ_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError)


def _tuplify(x):
  if isinstance(x, list):
    return tuple(_tuplify(v) for v in x)
  return x


def is_orbax_format(path) -> bool:
  """True for a model_config.json + params/ folder (else: config.json + params.npz)."""
  path = Path(path)
  return (path / "model_config.json").is_file() and (path / "params").is_dir()


def _read_json(file: Path) -> dict:
  try:
    fields = json.loads(file.read_text())
  except (ValueError, UnicodeDecodeError) as e:
    raise CorruptCheckpointError(
      f"checkpoint file {file} is not valid JSON ({e}); {_REDO}"
    ) from None
  if not isinstance(fields, dict):
    raise CorruptCheckpointError(
      f"checkpoint file {file} must hold a JSON object of model "
      f"config fields, got {type(fields).__name__}; {_REDO}"
    )
  return fields


def read_config(path=None, bundled=DEFAULT_CHECKPOINT) -> ModelConfig:
  """The ModelConfig of a checkpoint folder (default: `bundled`) without loading its
  parameters: cheap, so inputs can be checked against it before the slow load.

  bundled: the folder of the bundled checkpoint; a missing one gets a hint on what to run
  instead. Raises MissingCheckpointError (with what to do) if the folder or a file is missing,
  CorruptCheckpointError (naming the file) if its config is unreadable.
  """
  path = Path(bundled) if path is None else Path(path)
  if is_orbax_format(path):
    fields, file = _read_json(path / "model_config.json"), path / "model_config.json"
  else:
    missing = [n for n in ("config.json", "params.npz") if not (path / n).is_file()]
    if missing:
      hint = (
        " The bundled tiny checkpoint has not been trained and shipped yet; pass a "
        "checkpoint with --checkpoint, or run with --oracle."
        if path == bundled
        else ""
      )
      raise MissingCheckpointError(
        f"checkpoint {path}: missing {', '.join(missing)} (a "
        "checkpoint is a folder with config.json + params.npz, "
        "or model_config.json + params/ from convert-weights)."
        f"{hint}"
      )
    file = path / "config.json"
    fields = {k: _tuplify(v) for k, v in _read_json(file).items()}
  known = {f.name for f in dataclasses.fields(ModelConfig)}
  try:
    return ModelConfig(**{k: v for k, v in fields.items() if k in known})
  except (TypeError, ValueError) as e:
    raise CorruptCheckpointError(
      f"checkpoint file {file}: not a valid model config ({e}); {_REDO}"
    ) from None


def load_checkpoint(path=None, bundled=DEFAULT_CHECKPOINT):
  """Load a checkpoint folder of either format (default: `bundled`) -> (cfg, graphdef, params).

  Raises MissingCheckpointError (with what to do) if it does not exist,
  CorruptCheckpointError naming the file if one is truncated or unreadable, ValueError if its
  parameters do not match its config.
  """
  path = Path(bundled) if path is None else Path(path)
  cfg = read_config(path, bundled)
  if is_orbax_format(path):
    try:
      graphdef, params = load_params(path, cfg)
    except Exception as e:  # orbax raises assorted errors for damaged files
      raise CorruptCheckpointError(
        f"checkpoint {path / 'params'} does not restore "
        f"({type(e).__name__}: {str(e).splitlines()[0][:300]})"
        f"; run convert-weights again or copy it "
        "again"
      ) from None
    return cfg, graphdef, params
  graphdef, params = load_npz(path, cfg)
  return cfg, graphdef, params


# ------------------------------------------------------------------ config.json + params.npz
def save_npz(path, cfg: ModelConfig, params) -> Path:
  """Write a config.json + params.npz checkpoint folder (float arrays as given)."""
  path = Path(path)
  path.mkdir(parents=True, exist_ok=True)
  fields = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
  io_json.write(path / "config.json", fields)
  flat = {k: np.asarray(v) for k, v in flat_params(params).items()}
  np.savez(path / "params.npz", **flat)
  return path


def load_npz(path, cfg: ModelConfig, fresh=()):
  """(graphdef, params) of `path/params.npz` for `cfg`: every parameter of `init(cfg)` must be
  stored with its shape (ValueError otherwise), cast to the parameter's dtype;
  CorruptCheckpointError for a truncated or damaged file. Parameters whose path starts with one
  of the prefixes `fresh` (e.g. "view_rel_head") may be absent and keep `init(cfg, 0)`'s
  values (a head added to a trained model)."""
  path = Path(path)
  npz = path / "params.npz"

  def damaged(e):
    return CorruptCheckpointError(
      f"checkpoint file {npz} is truncated or damaged ({type(e).__name__}: {e}); {_REDO}"
    )

  graphdef, params = init(cfg, 0)
  try:
    stored = np.load(npz)
    names = set(stored.files)
  except _NPZ_ERRORS as e:
    raise damaged(e) from None
  flat = flat_params(params)
  fresh = tuple(f.rstrip("/") for f in fresh)
  new = {k for k in set(flat) - names if any(k == f or k.startswith(f + "/") for f in fresh)}
  absent = sorted(set(flat) - names - new)
  extra = sorted(names - set(flat))
  if absent or extra:
    raise ValueError(
      f"checkpoint {path}: parameters do not match the config (missing "
      f"{absent[:5]}{'...' if len(absent) > 5 else ''}, unexpected "
      f"{extra[:5]}{'...' if len(extra) > 5 else ''})"
    )

  def take(p, leaf):
    name = param_path(p)
    if name in new:
      return leaf
    try:
      arr = stored[name]
    except _NPZ_ERRORS as e:
      raise damaged(e) from None
    if arr.shape != leaf.shape:
      raise ValueError(
        f"checkpoint {path}: {name} has shape {arr.shape}, the config needs {leaf.shape}"
      )
    return jax.numpy.asarray(arr, leaf.dtype)

  with stored:
    params = jax.tree_util.tree_map_with_path(take, params)
  return graphdef, params


# ------------------------------------------------------------------ model_config.json + params/
def save_params(params, directory, cfg: ModelConfig) -> Path:
  """Write params as an orbax checkpoint at `directory/params` and the config as JSON."""
  import orbax.checkpoint as ocp

  directory = Path(directory).absolute()
  directory.mkdir(parents=True, exist_ok=True)
  pure = nnx.State(params).to_pure_dict() if not isinstance(params, dict) else params
  with ocp.StandardCheckpointer() as ckptr:
    ckptr.save(directory / "params", pure, force=True)
  io_json.write(directory / "model_config.json", dataclasses.asdict(cfg))
  return directory


def load_config(directory) -> ModelConfig:
  """The ModelConfig saved next to an orbax checkpoint (model_config.json)."""
  return ModelConfig(**json.loads((Path(directory) / "model_config.json").read_text()))


def load_params(directory, cfg: Optional[ModelConfig] = None):
  """Restore (graphdef, params) written by `save_params` (config from the checkpoint if None)."""
  import orbax.checkpoint as ocp

  directory = Path(directory).absolute()
  cfg = cfg or load_config(directory)
  graphdef, shapes = abstract_init(cfg)
  target = nnx.State(shapes).to_pure_dict()
  with ocp.StandardCheckpointer() as ckptr:
    restored = ckptr.restore(directory / "params", target)
  state = nnx.State(shapes)
  nnx.replace_by_pure_dict(state, restored)
  return graphdef, state


# ------------------------------------------------------------------ provenance
def write_version(path, stamp: dict) -> Path:
  """Write `stamp` (package version, git commit, step, config, command, ...) as the
  checkpoint folder's VERSION.json -> its path."""
  file = Path(path) / VERSION_FILE
  io_json.write(file, stamp)
  return file
