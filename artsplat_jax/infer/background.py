"""Which input pixels show the object and which the backdrop (host-side numpy + scipy).

The model makes one Gaussian per pixel, backdrop included; only the object's pixels belong in
the exports. The inputs are object shots on a plain backdrop (white for the rendered data), so:

1. the backdrop colour of an image is the median colour of its one-pixel border;
2. if fewer than `MIN_BORDER_FRACTION` of the border pixels are within `COLOR_TOLERANCE` of it,
   the backdrop is not plain and the whole image counts as object (nothing is removed);
3. otherwise the backdrop is every pixel within `COLOR_TOLERANCE` (max over RGB channels) of
   that colour that is connected (4-neighbourhood) to the border. Object regions of the
   backdrop's colour that the object encloses stay; object pixels of that colour touching the
   backdrop are lost (an object as white as its backdrop cannot be told apart by colour).

Users with their own masks pass them instead (`predict.reconstruct_images(..., masks=...)`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["COLOR_TOLERANCE", "MIN_BORDER_FRACTION", "foreground_masks", "backdrop_colors"]

# 4/255 in each channel: antialiased silhouette pixels (partial coverage of the object) differ
# by more, the rendered white backdrop is exact, and 8-bit photos of a lit white sweep vary by
# a few levels only in its flat part.
COLOR_TOLERANCE = 4.0 / 255.0
# Half the border must be backdrop-coloured (the object may touch or cross the border).
MIN_BORDER_FRACTION = 0.5


def _border(img: np.ndarray) -> np.ndarray:
  return np.concatenate([img[0], img[-1], img[1:-1, 0], img[1:-1, -1]], 0)


def backdrop_colors(images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """Per image the border's median colour [..., 3] and whether it is plain [...] bool."""
  imgs = np.asarray(images, np.float32)
  flat = imgs.reshape((-1,) + imgs.shape[-3:])
  cols, plain = [], []
  for im in flat:
    b = _border(im)
    c = np.median(b, 0)
    cols.append(c)
    plain.append(float((np.abs(b - c).max(-1) <= COLOR_TOLERANCE).mean()) >= MIN_BORDER_FRACTION)
  shape = imgs.shape[:-3]
  return np.asarray(cols, np.float32).reshape(shape + (3,)), np.asarray(plain).reshape(shape)


def foreground_masks(images: np.ndarray) -> np.ndarray:
  """Object pixels of images [..., H, W, 3] in [0, 1] -> bool [..., H, W] (see module doc).

  Images whose border is not a plain colour are all object (True everywhere).
  """
  from scipy import ndimage

  imgs = np.asarray(images, np.float32)
  if imgs.ndim < 3 or imgs.shape[-1] != 3:
    raise ValueError(f"foreground_masks: images must be [..., H, W, 3], got {imgs.shape}")
  h, w = imgs.shape[-3:-1]
  flat = imgs.reshape((-1, h, w, 3))
  cols, plain = backdrop_colors(flat)
  out = np.ones(flat.shape[:3], bool)
  for i, im in enumerate(flat):
    if not plain[i]:
      continue
    cand = np.abs(im - cols[i]).max(-1) <= COLOR_TOLERANCE
    lab, _ = ndimage.label(cand)  # 4-connectivity (the default structure)
    touching = np.unique(_border(lab[..., None])[:, 0])
    touching = touching[touching > 0]
    out[i] = ~np.isin(lab, touching)
  return out.reshape(imgs.shape[:-1])
