"""Joint-type confusion of a model on the moving pixels of training and validation examples: is
the object-level type choice on objects that mix doors and drawers (RESULTS, session 14) a
failure to fit the training objects, or to generalize from them?

  python benchmarks/diagnostics/type_confusion.py --checkpoint artsplat_jax/assets/tiny \
      --config configs/tiny_long.py:render+viewjoints+relbins+relaux \
      --root /work/data_cache/proc112 --examples 150

For each split (train, val: the examples as the training iterators draw them) prints, over the
GT-moving foreground pixels (GT type revolute or prismatic), the confusion of the predicted type
(argmax of the joint map's type channels) and, for the examples whose visible moving pixels mix
both types (each type > 5% of them), the share of those pixels given the minority GT type's
label and the per-example "one type" rate (> 95% of the moving pixels predicted as one type).
"""

import argparse

import numpy as np

from artsplat_jax.geometry.joints import JM_TYPE
from artsplat_jax.infer import predict
from artsplat_jax.train import data as data_lib
from artsplat_jax.train.config_spec import load_config


def confusion(model, it, n):
  """[3, 3] pixel counts (GT type x predicted type) over the GT-moving foreground pixels, and
  per mixed example (minority-type recall, one-type flag)."""
  conf = np.zeros((3, 3), np.int64)
  mixed = []
  done = 0
  while done < n:
    batch = next(it)
    for b in range(batch["images"].shape[0]):
      if done >= n:
        break
      done += 1
      preds = predict.predict(model, np.asarray(batch["images"][b], np.float32))
      gt = np.asarray(batch["joint_map"][b])[..., JM_TYPE].argmax(-1)
      pr = np.asarray(preds.joint_map)[..., JM_TYPE].argmax(-1)
      fg = np.asarray(batch["mask"][b], bool) & (gt > 0)
      np.add.at(conf, (gt[fg], pr[fg]), 1)
      counts = np.bincount(gt[fg], minlength=3)[1:]
      if fg.sum() and counts.min() > 0.05 * fg.sum():
        minority = 1 + int(np.argmin(counts))
        sel = fg & (gt == minority)
        moving_pred = np.bincount(pr[fg], minlength=3)[1:]
        mixed.append(
          (np.mean(pr[sel] == minority), moving_pred.max() > 0.95 * max(moving_pred.sum(), 1))
        )
  return conf, mixed


def main():
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  ap.add_argument("--checkpoint", default=None, help="exported model folder (default: bundled)")
  ap.add_argument("--config", required=True, help="the model's training config (data settings)")
  ap.add_argument("--root", required=True, help="the training store")
  ap.add_argument("--examples", type=int, default=150)
  ap.add_argument("--splits", default="train,val", help="comma-separated: train, val")
  args = ap.parse_args()
  config = load_config(args.config)
  config.data.root = args.root
  model = predict.load_model(args.checkpoint)
  names = ("static", "revolute", "prismatic")
  for split in args.splits.split(","):
    conf, mixed = confusion(model, data_lib.make_iterator(config.data, split), args.examples)
    print(f"== {split}: {args.examples} examples, GT-moving pixels by GT type (rows) -> predicted")
    for i in (1, 2):
      row = conf[i] / max(conf[i].sum(), 1)
      print(f"  {names[i]:9s} " + "  ".join(f"{names[j]} {row[j]:.1%}" for j in range(3)))
    if mixed:
      rec, one = np.array([m[0] for m in mixed]), np.array([m[1] for m in mixed])
      print(
        f"  {len(mixed)} mixed-type examples: minority type's pixels right {rec.mean():.1%} "
        f"(median {np.median(rec):.1%}); one predicted type (> 95%) on {one.mean():.0%}"
      )


if __name__ == "__main__":
  main()
