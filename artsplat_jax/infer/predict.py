"""The model path: load a checkpoint, run the jitted forward, post-process into a Reconstruction.

Checkpoint folders (both formats, VERSION.json, the bundled `DEFAULT_CHECKPOINT` in
`artsplat_jax/assets/tiny/`) are read and written by `model.checkpoint_formats`; `load_model`,
`read_config` and `save_model` here are its inference entry points.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from pathlib import Path

import jax
import numpy as np

from artsplat_jax.infer.reconstruction import PostConfig, Reconstruction, postprocess
from artsplat_jax.model import checkpoint_formats
from artsplat_jax.model.checkpoint_formats import CorruptCheckpointError, MissingCheckpointError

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
  "fit_to_model",
  "predict",
  "reconstruct",
  "reconstruct_images",
]

# Read at call time (not bound as a default argument), so a caller may point it elsewhere.
DEFAULT_CHECKPOINT = checkpoint_formats.DEFAULT_CHECKPOINT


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


def save_model(path, cfg, params) -> Path:
  """Write a checkpoint folder readable by `load_model` (config.json + params.npz)."""
  return checkpoint_formats.save_npz(path, cfg, params)


def read_config(path=None):
  """The model.ModelConfig of a checkpoint folder (default: bundled) without loading its
  parameters: cheap, so inputs can be checked against it before the slow load.

  Raises MissingCheckpointError (with what to do) if the folder or a file is missing,
  CorruptCheckpointError (naming the file) if its config is unreadable.
  """
  return checkpoint_formats.read_config(path, bundled=DEFAULT_CHECKPOINT)


def load_model(path=None) -> LoadedModel:
  """Load a checkpoint folder (default: the bundled tiny checkpoint).

  Raises MissingCheckpointError (with what to do) if it does not exist,
  CorruptCheckpointError naming the file if one is truncated or unreadable, ValueError if its
  parameters do not match its config.
  """
  path = DEFAULT_CHECKPOINT if path is None else Path(path)
  cfg, graphdef, params = checkpoint_formats.load_checkpoint(path, bundled=DEFAULT_CHECKPOINT)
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


def _fit_factor(h: int, w: int, cfg) -> int:
  """The box-filter factor `fit_to_model` applies to h x w frames (1: none)."""
  res = model_resolution(cfg)
  k = w // res if w > res and w % res == 0 else 1
  return 1 if h % k else k


def fit_to_model(images, cfg, masks=None):
  """Bring images [S, V, H, W, 3] that are an integer multiple k > 1 of the model's resolution
  (`model_resolution`) down to it by the k x k box filter that training's `data.downsample`
  uses (`data.resample`), so a model trained on a store downsampled by k (e.g. the 56² tiny
  probes on the 112² store) sees its training resolution. Masks [S, V, H, W] bool (optional)
  keep a coarse pixel where its whole block is kept. Anything else is returned unchanged.

  Returns (images, masks, k) with k = 1 when nothing changed.
  """
  imgs = np.asarray(images, np.float32)
  if imgs.ndim != 5:
    return images, masks, 1  # predict's checks name the problem
  k = _fit_factor(imgs.shape[-3], imgs.shape[-2], cfg)
  if k == 1:
    return images, masks, 1
  from artsplat_jax.data.resample import blocks

  if masks is not None:
    masks = np.asarray(masks, bool)
    if masks.shape != imgs.shape[:-1]:
      raise ValueError(f"fit_to_model: masks must be {imgs.shape[:-1]}, got {masks.shape}")
    masks = blocks(masks, k).all(axis=-1)
  return blocks(imgs, k, 1).mean(axis=-2).astype(np.float32), masks, k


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

  Images an integer multiple of the model's resolution are box-filtered down to it first
  (`fit_to_model`, masks with them): the Reconstruction's cameras and image size are then the
  model's (renders at other cameras take their own size).

  Only object pixels make Gaussians: `masks` [S, V, H, W] bool if given, else (with
  remove_background) `background.foreground_masks(images)` (the plain backdrop connected to
  the image border is dropped); remove_background=False keeps every pixel.
  """
  from artsplat_jax.infer.background import foreground_masks

  imgs = check_images(images, model.cfg, warn_small=False)  # before any reshaping
  if masks is not None:
    masks = np.asarray(masks, bool)
    if masks.shape != imgs.shape[:-1]:
      raise ValueError(
        f"reconstruct_images: masks must be {imgs.shape[:-1]} (one per "
        f"image pixel), got {masks.shape}"
      )
  imgs, masks, _ = fit_to_model(imgs, model.cfg, masks)
  t0 = time.perf_counter()
  preds = predict(model, imgs)
  jax.block_until_ready(preds.joint_map)
  t1 = time.perf_counter()
  if masks is None and remove_background:
    masks = foreground_masks(imgs)
  recon = reconstruct(preds, model.cfg.sh_degree, config, valid=masks)
  recon.timings["forward"] = t1 - t0
  return recon, preds
