"""Make docs/demo.png from an `artsplat demo --out DIR` folder.

  python docs/make_demo_picture.py DIR docs/demo.png

Top two rows: the 2 states x 4 input views (from DIR/axes/, i.e. with any predicted axes drawn);
bottom row: 4 frames of DIR/orbit.gif (renders of the reconstructed Gaussians, at the model's
resolution: 56² for the 56² models, which see the 112² inputs box-filtered). Every tile is
upscaled by nearest neighbour to the largest tile, then the picture 2x, so 112² images stay
readable.
"""

import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np


def _tile(x: np.ndarray, size: int) -> np.ndarray:
  """Square tile [h, w, 3] -> [size, size, 3] by integer nearest-neighbour upscaling."""
  k = size // x.shape[0]
  if x.shape[0] != x.shape[1] or k * x.shape[0] != size:
    raise ValueError(f"make_demo_picture: tile {x.shape} does not upscale to {size}²")
  return x.repeat(k, 0).repeat(k, 1)


def main(src: str, dst: str) -> None:
  src = Path(src)
  tiles = [
    [iio.imread(src / "axes" / f"axes_s{s}_v{v}.png")[..., :3] for v in range(4)] for s in (0, 1)
  ]
  orbit = iio.imread(src / "orbit.gif")[..., :3]
  idx = np.linspace(0, len(orbit), 4, endpoint=False).astype(int)
  tiles.append([orbit[i] for i in idx])
  size = max(t.shape[0] for row in tiles for t in row)
  img = np.concatenate([np.concatenate([_tile(t, size) for t in row], 1) for row in tiles], 0)
  img = img.repeat(2, 0).repeat(2, 1)
  iio.imwrite(dst, img.astype(np.uint8))
  print(f"wrote {dst} {img.shape}")


if __name__ == "__main__":
  main(*sys.argv[1:3])
