"""Camera rotation error on the training-layout validation split, by the GT elevation of the
frame: do two models differ on the high (near top-down) views that the evaluation layout
(App. C, input views at 5-60 deg) never shows?

  python benchmarks/diagnostics/val_elevation.py --config=configs/tiny_long.py:render+viewjoints \
      --data /work/data_cache/proc112 artsplat_jax/assets/tiny /work/ship/other

The config gives the data settings of training's validation (`train.eval_batches` examples of
the val split, the same seed); each model is an exported folder. Prints per model the mean
per-frame error (frames 1..7, as training's `rot_err_deg`) over all frames and per band of the
frame's GT elevation in the object frame (frame counts in brackets), with the median and the
share of frames off by more than 60 deg (viewpoint flips).
"""

from __future__ import annotations

import argparse

import numpy as np

BANDS = ((-1.0, 30.0), (30.0, 60.0), (60.0, 72.0), (72.0, 91.0))


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  ap.add_argument("--config", required=True)
  ap.add_argument("--data", required=True)
  ap.add_argument("models", nargs="+")
  a = ap.parse_args(argv)

  import jax.numpy as jnp

  from artsplat_jax.geometry import rotation_angle
  from artsplat_jax.geometry.view_bins import view_angles
  from artsplat_jax.infer import predict
  from artsplat_jax.train import data as data_lib
  from artsplat_jax.train.config_spec import load_config

  cfg = load_config(a.config)
  cfg.data.root = a.data
  it = data_lib.make_iterator(cfg.data, "val")
  batches = [next(it) for _ in range(cfg.train.eval_batches)]
  print(
    "| model | frames | rot° | " + " | ".join(f"el {lo:.0f}-{hi:.0f}°" for lo, hi in BANDS) + " |"
  )
  print("|---|---|---|" + "---|" * len(BANDS))
  for m in a.models:
    model = predict.load_model(m)
    errs, els = [], []
    for b in batches:
      for i in range(b["images"].shape[0]):
        p = model(jnp.asarray(b["images"][i]))
        pe = np.asarray(p.extrinsics, np.float64).reshape(-1, 3, 4)[1:, :, :3]
        ge = np.asarray(b["extrinsics"][i], np.float64).reshape(-1, 3, 4)[1:, :, :3]
        errs.append(np.degrees(np.asarray(rotation_angle(pe, ge))))
        _, el = view_angles(jnp.asarray(b["object_extrinsics"][i][..., :3, :3]))
        els.append(np.degrees(np.asarray(el)).reshape(-1)[1:])
    e, el = np.concatenate(errs), np.concatenate(els)
    cells = []
    for lo, hi in BANDS:
      sel = (el > lo) & (el <= hi)
      cells.append(f"{e[sel].mean():.1f} ({sel.sum()})" if sel.any() else "–")
    print(
      f"| {m} | {e.size} | {e.mean():.1f} | {np.median(e):.1f} | {np.mean(e > 60):.1%} | "
      + " | ".join(cells)
      + " |"
    )


if __name__ == "__main__":
  main()
