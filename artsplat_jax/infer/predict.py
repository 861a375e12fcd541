"""The model path: load a checkpoint, run the jitted forward, post-process into a Reconstruction.

Checkpoint formats read by `load_model`, a folder with either
  * model_config.json + params/  the orbax checkpoint of `model.weights.save_params` (what
    `artsplat convert-weights` writes), or
  * config.json + params.npz     the ModelConfig fields (JSON) and one array per parameter keyed
    by its '/'-joined path (`model.flat_params`), written by `save_model` (no orbax needed).
The bundled tiny checkpoint lives in `artsplat_jax/assets/tiny/` (`DEFAULT_CHECKPOINT`).
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings
import zipfile
import zlib
from pathlib import Path

import jax
import numpy as np

from artsplat_jax.infer.reconstruction import PostConfig, Reconstruction, postprocess

__all__ = [
  "DEFAULT_CHECKPOINT",
  "LoadedModel",
  "MissingCheckpointError",
  "CorruptCheckpointError",
  "read_config",
  "load_model",
  "save_model",
  "model_resolution",
  "check_images",
  "predict",
  "reconstruct",
  "reconstruct_images",
]

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "assets" / "tiny"


class MissingCheckpointError(FileNotFoundError):
  """The checkpoint folder (or one of its files) does not exist."""


class CorruptCheckpointError(ValueError):
  """A checkpoint file exists but cannot be read (truncated, not JSON, ...)."""


_REDO = (
  "re-export the checkpoint (python -m artsplat_jax.train.export ...) or copy it again; "
  "the bundled one is restored by reinstalling artsplat-jax"
)


@dataclasses.dataclass
class LoadedModel:
  """cfg: model.ModelConfig; graphdef/params: nnx.split of the model; path: where from."""

  cfg: object
  graphdef: object
  params: object
  path: Path

  def __call__(self, images):
    return _jitted_apply()(self.graphdef, self.params, images)


_APPLY = None


def _jitted_apply():
  """One jitted `model.apply` for the process (graphdef static), so models loaded again with
  the same architecture reuse the compiled forward."""
  global _APPLY
  if _APPLY is None:
    from artsplat_jax import model as model_lib

    _APPLY = jax.jit(model_lib.apply, static_argnums=0)
  return _APPLY


def _tuplify(x):
  if isinstance(x, list):
    return tuple(_tuplify(v) for v in x)
  return x


def save_model(path, cfg, params) -> Path:
  """Write a checkpoint folder readable by `load_model` (config.json + params.npz)."""
  from artsplat_jax import model as model_lib

  path = Path(path)
  path.mkdir(parents=True, exist_ok=True)
  fields = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
  from artsplat_jax import io_json

  io_json.write(path / "config.json", fields)
  flat = {k: np.asarray(v) for k, v in model_lib.flat_params(params).items()}
  np.savez(path / "params.npz", **flat)
  return path


def _orbax_format(path: Path) -> bool:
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


def read_config(path=None):
  """The model.ModelConfig of a checkpoint folder (default: bundled) without loading its
  parameters: cheap, so inputs can be checked against it before the slow load.

  Raises MissingCheckpointError (with what to do) if the folder or a file is missing,
  CorruptCheckpointError (naming the file) if its config is unreadable.
  """
  from artsplat_jax import model as model_lib

  path = DEFAULT_CHECKPOINT if path is None else Path(path)
  if _orbax_format(path):
    fields, file = _read_json(path / "model_config.json"), path / "model_config.json"
  else:
    missing = [n for n in ("config.json", "params.npz") if not (path / n).is_file()]
    if missing:
      hint = (
        " The bundled tiny checkpoint has not been trained and shipped yet; pass a "
        "checkpoint with --checkpoint, or run with --oracle."
        if path == DEFAULT_CHECKPOINT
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
  known = {f.name for f in dataclasses.fields(model_lib.ModelConfig)}
  try:
    return model_lib.ModelConfig(**{k: v for k, v in fields.items() if k in known})
  except (TypeError, ValueError) as e:
    raise CorruptCheckpointError(
      f"checkpoint file {file}: not a valid model config ({e}); {_REDO}"
    ) from None


# What numpy / zipfile raise for a truncated or damaged .npz (while opening or reading).
_NPZ_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError)


def load_model(path=None) -> LoadedModel:
  """Load a checkpoint folder (default: the bundled tiny checkpoint).

  Raises MissingCheckpointError (with what to do) if it does not exist,
  CorruptCheckpointError naming the file if one is truncated or unreadable, ValueError if its
  parameters do not match its config.
  """
  from artsplat_jax import model as model_lib

  path = DEFAULT_CHECKPOINT if path is None else Path(path)
  cfg = read_config(path)
  if _orbax_format(path):
    from artsplat_jax.model import weights

    try:
      graphdef, params = weights.load_params(path, cfg)
    except Exception as e:  # orbax raises assorted errors for damaged files
      raise CorruptCheckpointError(
        f"checkpoint {path / 'params'} does not restore "
        f"({type(e).__name__}: {str(e).splitlines()[0][:300]})"
        f"; run convert-weights again or copy it "
        "again"
      ) from None
    return LoadedModel(cfg=cfg, graphdef=graphdef, params=params, path=path)
  npz = path / "params.npz"

  def damaged(e):
    return CorruptCheckpointError(
      f"checkpoint file {npz} is truncated or damaged ({type(e).__name__}: {e}); {_REDO}"
    )

  graphdef, params = model_lib.init(cfg, 0)
  try:
    stored = np.load(npz)
    names = set(stored.files)
  except _NPZ_ERRORS as e:
    raise damaged(e) from None
  flat = model_lib.flat_params(params)
  absent = sorted(set(flat) - names)
  extra = sorted(names - set(flat))
  if absent or extra:
    raise ValueError(
      f"checkpoint {path}: parameters do not match the config (missing "
      f"{absent[:5]}{'...' if len(absent) > 5 else ''}, unexpected "
      f"{extra[:5]}{'...' if len(extra) > 5 else ''})"
    )

  def take(p, leaf):
    try:
      arr = stored[model_lib.param_path(p)]
    except _NPZ_ERRORS as e:
      raise damaged(e) from None
    if arr.shape != leaf.shape:
      raise ValueError(
        f"checkpoint {path}: {model_lib.param_path(p)} has shape "
        f"{arr.shape}, the config needs {leaf.shape}"
      )
    return jax.numpy.asarray(arr, leaf.dtype)

  with stored:
    params = jax.tree_util.tree_map_with_path(take, params)
  return LoadedModel(cfg=cfg, graphdef=graphdef, params=params, path=path)


def model_resolution(cfg) -> int:
  """The image width the model runs at by default: its img_size, at most 448 (the paper runs
  at 448; VGGT-1B's pos-embed table is stored for 518)."""
  return min(448, int(cfg.img_size))


def check_images(images, cfg=None, warn_small: bool = True) -> np.ndarray:
  """Check an image batch for `predict` -> float32 [S, V, H, W, 3].

  Raises ValueError for a non-float dtype (e.g. uint8 0-255: divide by 255), values outside
  [0, 1], and everything `model.validate_images` rejects (shape, S >= 2, H/W multiples of 14,
  non-finite pixels). Warns when the images are much smaller (under half) than the model's
  resolution (`model_resolution`): the model then sees a fraction of the detail it was
  trained on.
  """
  from artsplat_jax import model as model_lib

  parts = images if isinstance(images, (list, tuple)) else [images]
  for x in parts:
    dt = np.asarray(x).dtype if not hasattr(x, "dtype") else np.dtype(x.dtype)
    if not np.issubdtype(dt, np.floating):
      hint = " (8-bit images: divide by 255)" if np.issubdtype(dt, np.integer) else ""
      raise ValueError(f"images: expected floats in [0, 1], got dtype {dt}{hint}")
  arr = model_lib.validate_images(
    [np.asarray(x, np.float32) for x in images]
    if isinstance(images, (list, tuple))
    else np.asarray(images, np.float32),
    cfg,
  )
  arr = np.asarray(arr, np.float32)
  lo, hi = float(arr.min()), float(arr.max())
  if lo < 0.0 or hi > 1.0:
    hint = " (0-255 values: divide by 255)" if hi > 1.0 and hi <= 255.0 and lo >= 0 else ""
    raise ValueError(f"images: values must lie in [0, 1], got [{lo:.4g}, {hi:.4g}]{hint}")
  if cfg is not None and warn_small:
    res = model_resolution(cfg)
    h, w = arr.shape[2:4]
    if max(h, w) * 2 < res:
      warnings.warn(
        f"images are {h}x{w} px, much smaller than the model's {res} px: "
        "expect a coarse, unreliable reconstruction",
        stacklevel=3,
      )
  return arr


def predict(model: LoadedModel, images) -> object:
  """Jitted forward on images [S, V, H, W, 3] float in [0, 1] -> model.Predictions (device
  arrays).

  Checks the images first (`check_images`: float dtype, values in [0, 1], S >= 2, H, W
  multiples of 14, finite; a warning if much smaller than the model's resolution)."""
  return model(check_images(images, model.cfg))


_ACTIVATE = None


def raw_activation(sh_degree: int):
  """merged raw [M, 83] -> dict of numpy activated parameters, with AnySplat's activation
  (`model.heads.gaussian.activate_gaussians`) jitted once per process: M is padded to a power
  of two so successive reconstructions reuse the compile."""
  global _ACTIVATE
  if _ACTIVATE is None:
    from artsplat_jax.model.heads.gaussian import activate_gaussians

    _ACTIVATE = jax.jit(activate_gaussians, static_argnums=1)

  def act(raw):
    raw = np.asarray(raw, np.float32)
    m = raw.shape[0]
    padded = np.zeros((max(1024, 1 << max(m - 1, 0).bit_length()), raw.shape[1]), np.float32)
    padded[:m] = raw
    out = _ACTIVATE(padded, sh_degree)
    return {k: np.asarray(v)[:m] for k, v in out.items()}

  return act


def reconstruct(
  preds, sh_degree: int, config: PostConfig = PostConfig(), valid=None
) -> Reconstruction:
  """Post-process model Predictions (AnySplat raw-channel voxel merge, then activation).

  valid: optional [S, V, H, W] bool, the pixels that may make Gaussians (the object's; see
  `infer.background`); None keeps every pixel.

  The predicted intrinsics follow VGGT's integer-pixel convention (`unproject_depth`); the
  Reconstruction stores them in the rasterizer's pixel-centre convention
  (`geometry.vggt_to_pixel_center_K`), so renders at the input cameras line up with the inputs.
  """
  from artsplat_jax import geometry

  act = raw_activation(sh_degree)
  g = preds.gaussians
  fields = dict(
    gaussians=dict(
      means=np.asarray(g.means),
      quats=np.asarray(g.quats),
      scales=np.asarray(g.scales),
      opacities=np.asarray(g.opacities),
      sh=np.asarray(g.sh),
    ),
    gaussians_raw=np.asarray(preds.gaussians_raw),
    merge_conf=np.asarray(preds.merge_conf),
    joint_map=np.asarray(preds.joint_map),
    depth_conf=np.asarray(preds.depth_conf),
    extrinsics=np.asarray(preds.extrinsics),
    intrinsics=np.asarray(geometry.vggt_to_pixel_center_K(preds.intrinsics)),
  )
  if valid is not None:
    fields["valid"] = np.asarray(valid, bool)
  return postprocess(fields, config, raw_to_gaussians=act)


def reconstruct_images(
  model: LoadedModel,
  images,
  config: PostConfig = PostConfig(),
  masks=None,
  remove_background: bool = True,
):
  """images [S, V, H, W, 3] -> (Reconstruction, Predictions); timings in recon.timings
  (forward includes compilation on the first call).

  Only object pixels make Gaussians: `masks` [S, V, H, W] bool if given, else (with
  remove_background) `background.foreground_masks(images)` (the plain backdrop connected to
  the image border is dropped); remove_background=False keeps every pixel.
  """
  from artsplat_jax.infer.background import foreground_masks

  t0 = time.perf_counter()
  preds = predict(model, images)
  jax.block_until_ready(preds.joint_map)
  t1 = time.perf_counter()
  imgs = np.asarray(images, np.float32)
  if masks is not None:
    masks = np.asarray(masks, bool)
    if masks.shape != imgs.shape[:-1]:
      raise ValueError(
        f"reconstruct_images: masks must be {imgs.shape[:-1]} (one per "
        f"image pixel), got {masks.shape}"
      )
  elif remove_background:
    masks = foreground_masks(imgs)
  recon = reconstruct(preds, model.cfg.sh_degree, config, valid=masks)
  recon.timings["forward"] = t1 - t0
  return recon, preds
