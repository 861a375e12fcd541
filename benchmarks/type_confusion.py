"""Per-pixel joint-type confusion of a checkpoint on validation examples (a training diagnostic).

  python benchmarks/type_confusion.py --data /work/data_cache/proc112 [--checkpoint DIR] [--n 6]

Rows: GT class (static, revolute, prismatic) over foreground pixels; columns: the argmax of the
predicted type logits; entries are fractions of all foreground pixels. A model that predicts
"static" everywhere (inference then finds no part) shows up as a single non-zero column.
"""

import argparse

import numpy as np

from artsplat_jax.infer.predict import load_model, predict
from artsplat_jax.train import data as data_lib
from configs.tiny_stage1 import get_config


def main():
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--data", required=True, help="store root (tiny resolution)")
  ap.add_argument("--checkpoint", default=None, help="default: the bundled tiny model")
  ap.add_argument("--split", default="val")
  ap.add_argument("--n", type=int, default=6, help="examples")
  a = ap.parse_args()
  c = get_config()
  c.data.root = a.data
  model = load_model(a.checkpoint)
  it = data_lib.make_iterator(c.data, a.split)
  conf = np.zeros((3, 3))
  for _ in range(a.n):
    ex = {k: np.asarray(v)[0] for k, v in next(it).items()}
    jm = np.asarray(predict(model, ex["images"]).joint_map)
    fg = ex["mask"]
    np.add.at(conf, (ex["joint_map"][..., :3].argmax(-1)[fg], jm[..., :3].argmax(-1)[fg]), 1)
  print("rows GT static/revolute/prismatic, columns predicted; fractions of foreground pixels")
  print(np.round(conf / conf.sum(), 3))
  print("recall per GT class", np.round(np.diag(conf) / np.maximum(conf.sum(1), 1), 3))


if __name__ == "__main__":
  main()
