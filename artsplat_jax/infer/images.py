"""Loading user images for reconstruction: decode, check, VGGT-style resize + crop, group by state.

VGGT's "crop" preprocessing (its demo loader), generalised to a target width `size`: resize to
width `size` (bicubic), height round(h * size / w / 14) * 14, centre-crop the height to `size` if
it is taller. RGBA is composited on white. Images of different aspect ratios are padded with
white to the tallest height (as VGGT's loader does), so a batch always has one shape.
Images that must be upscaled more than `MAX_UPSCALE` times get a warning (the model then sees
interpolated pixels, not detail).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

__all__ = [
  "IMAGE_SUFFIXES",
  "load_image",
  "vggt_resize_crop",
  "load_state_folders",
  "load_labelled_images",
  "stack_states",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff")
PATCH = 14
MAX_UPSCALE = 2.0  # warn above this resize factor


def load_image(path) -> np.ndarray:
  """Decode an RGB(A) image file -> [H, W, 3] float32 in [0, 1] (alpha composited on white).

  Raises ValueError for unreadable files and for non-colour images (greyscale, CMYK, ...).
  """
  path = Path(path)
  try:
    with Image.open(path) as im:
      im.load()
      mode = im.mode
      if mode == "P":
        im = im.convert("RGBA")
        mode = "RGBA"
      if mode not in ("RGB", "RGBA"):
        raise ValueError(f"image {path}: mode {mode!r} is not RGB; convert it to colour RGB first")
      arr = np.asarray(im, np.float32) / 255.0
  except (UnidentifiedImageError, OSError) as e:
    raise ValueError(f"image {path}: cannot be read as an image ({e})") from None
  if mode == "RGBA":
    a = arr[..., 3:4]
    arr = arr[..., :3] * a + (1.0 - a)
  return np.ascontiguousarray(arr[..., :3])


def vggt_resize_crop(img: np.ndarray, size: int) -> np.ndarray:
  """VGGT "crop" preprocessing of one image [H, W, 3] in [0, 1] to width `size` (a multiple of
  14); height a multiple of 14, at most `size`. -> [H', size, 3] float32."""
  if size <= 0 or size % PATCH:
    raise ValueError(f"vggt_resize_crop: size must be a positive multiple of {PATCH}, got {size}")
  h, w = img.shape[:2]
  new_h = max(PATCH, int(round(h * size / w / PATCH)) * PATCH)
  im = Image.fromarray((np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8))
  im = im.resize((size, new_h), Image.Resampling.BICUBIC)
  out = np.asarray(im, np.float32) / 255.0
  if new_h > size:
    top = (new_h - size) // 2
    out = out[top : top + size]
  return out


def _pad_white(imgs: list) -> np.ndarray:
  h = max(x.shape[0] for x in imgs)
  out = []
  for x in imgs:
    top = (h - x.shape[0]) // 2
    pad = np.ones((h,) + x.shape[1:], np.float32)
    pad[top : top + x.shape[0]] = x
    out.append(pad)
  return np.stack(out)


def _warn_upscaled(per_state: list, size: int, names=None) -> None:
  """One warning naming the images whose width is upscaled more than MAX_UPSCALE times."""
  small = []
  for si, imgs in enumerate(per_state):
    for vi, x in enumerate(imgs):
      if size / x.shape[1] > MAX_UPSCALE:
        name = str(names[si][vi]) if names is not None else f"state {si} view {vi}"
        small.append(f"{name} ({x.shape[1]}x{x.shape[0]})")
  if small:
    n = sum(len(v) for v in per_state)
    warnings.warn(
      f"{len(small)} of {n} input images are much smaller than the model's "
      f"{size} px and are upscaled more than {MAX_UPSCALE:g}x: "
      f"{', '.join(small[:3])}{', ...' if len(small) > 3 else ''}; expect a "
      f"blurry, unreliable reconstruction (give images at least "
      f"{int(np.ceil(size / MAX_UPSCALE))} px wide)",
      stacklevel=3,
    )


def stack_states(per_state: list, size: int, names=None) -> np.ndarray:
  """[[img, ...] per state] -> [S, V, H, W, 3] after `vggt_resize_crop` (checks S, V).

  names: optional [[file name, ...] per state], for the warning about small images."""
  if len(per_state) < 2:
    raise ValueError(
      f"reconstruct needs images of at least 2 articulation states, got {len(per_state)}"
    )
  views = [len(v) for v in per_state]
  if len(set(views)) != 1 or views[0] == 0:
    raise ValueError(f"every state needs the same (non-zero) number of views, got {views}")
  _warn_upscaled(per_state, size, names)
  flat = [vggt_resize_crop(x, size) for v in per_state for x in v]
  arr = _pad_white(flat)
  return arr.reshape((len(per_state), views[0]) + arr.shape[1:])


def _images_in(folder: Path) -> list:
  return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def load_state_folders(folder, size: int = 448):
  """A folder with one sub-folder per state (sorted by name), images sorted by name inside.

  Returns (images [S, V, H, W, 3] float32, files [[Path]] per state).
  """
  folder = Path(folder)
  if not folder.is_dir():
    raise ValueError(f"input {folder}: not a folder")
  subs = sorted(p for p in folder.iterdir() if p.is_dir())
  if not subs:
    raise ValueError(
      f"input {folder}: expected one sub-folder of images per articulation "
      "state (e.g. state_a/, state_b/), found none"
    )
  files = [_images_in(s) for s in subs]
  for s, f in zip(subs, files):
    if not f:
      raise ValueError(f"input {s}: no images ({', '.join(IMAGE_SUFFIXES)})")
  imgs = [[load_image(p) for p in f] for f in files]
  return stack_states(imgs, size, files), files


def load_labelled_images(paths, states, size: int = 448):
  """Images with explicit state labels (any hashable; states ordered by first appearance).

  Returns (images [S, V, H, W, 3], files [[Path]] per state).
  """
  paths = [Path(p) for p in paths]
  if len(paths) != len(states):
    raise ValueError(f"got {len(paths)} images but {len(states)} state labels")
  order = list(dict.fromkeys(states))
  files = [[p for p, s in zip(paths, states) if s == lab] for lab in order]
  imgs = [[load_image(p) for p in f] for f in files]
  return stack_states(imgs, size, files), files
