"""Make docs/demo.png from an `artsplat demo --out DIR` folder.

  python docs/make_demo_picture.py DIR docs/demo.png

Top two rows: the 2 states x 4 input views (from DIR/axes/, i.e. with any predicted axes drawn);
bottom row: 4 frames of DIR/orbit.gif (renders of the reconstructed Gaussians). 2x nearest
upscaling so the 112² images stay readable.
"""

import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np


def main(src: str, dst: str) -> None:
  src = Path(src)
  rows = []
  for s in (0, 1):
    rows.append(
      np.concatenate(
        [iio.imread(src / "axes" / f"axes_s{s}_v{v}.png")[..., :3] for v in range(4)], 1
      )
    )
  orbit = iio.imread(src / "orbit.gif")[..., :3]
  idx = np.linspace(0, len(orbit), 4, endpoint=False).astype(int)
  rows.append(np.concatenate([orbit[i] for i in idx], 1))
  w = min(r.shape[1] for r in rows)
  img = np.concatenate([r[:, :w] for r in rows], 0)
  img = img.repeat(2, 0).repeat(2, 1)
  iio.imwrite(dst, img.astype(np.uint8))
  print(f"wrote {dst} {img.shape}")


if __name__ == "__main__":
  main(*sys.argv[1:3])
