"""Report: aggregates per split, markdown with the paper's rows beside ours, JSON round trip."""

import json

import numpy as np

from artsplat_jax.eval.protocol import aggregate
from artsplat_jax.eval.report import PAPER_ROWS, markdown_table, write_report


def _r(n_gt, ang, ok=True, psnr=25.0):
  return dict(
    name=f"o{n_gt}{ang}",
    n_gt=n_gt,
    n_pred=n_gt if ok else n_gt - 1,
    count_ok=ok,
    ang=ang,
    pos=0.01,
    cd_w=0.001,
    cd_s=0.002,
    cd_m=float("nan"),
    psnr=psnr,
    ssim=0.9,
    time_reconstruct=1.0,
    time_eval=2.0,
    warnings=[],
  )


def test_aggregate_splits_and_nan_handling():
  res = [_r(1, 2.0), _r(1, 4.0, ok=False), _r(3, 10.0)]
  agg = aggregate(res)
  assert agg["single-joint"]["objects"] == 2 and agg["multi-joint"]["objects"] == 1
  assert agg["single-joint"]["ang"] == 3.0 and agg["single-joint"]["count_accuracy"] == 0.5
  assert np.isnan(agg["all"]["cd_m"]) and agg["all"]["objects"] == 3


def test_markdown_and_json(tmp_path):
  res = [_r(1, 2.0), _r(2, 6.0)]
  out = dict(objects=res, aggregates=aggregate(res))
  md = markdown_table(out["aggregates"], "oracle")
  for split in PAPER_ROWS:
    assert f"| {split} | ArtSplat (paper) | " in md
    assert f"| {split} | **oracle** " in md
  paths = write_report(tmp_path, out, "oracle", meta=dict(split="test"))
  back = json.loads(open(paths["json"]).read())
  assert back["label"] == "oracle" and len(back["objects"]) == 2
  assert "o12.0" in open(paths["markdown"]).read()
