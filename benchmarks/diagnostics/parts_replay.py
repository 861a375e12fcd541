"""Part discovery replayed offline: record what `discover_parts` sees once, then score
post-processing settings on it without running the model again.

  # 1. record (runs the model on every object of the split; ~4 s per object on 2 cores)
  python benchmarks/diagnostics/parts_replay.py record --data /work/data_cache/val_aa \
      --split test --checkpoint artsplat_jax/assets/tiny --out /work/replay/val_aa
  # 2. score settings (the `--post parts.*` keys of `artsplat evaluate`, without the prefix)
  python benchmarks/diagnostics/parts_replay.py score /work/replay/val_aa \
      --set "" --set "join_fragments=true" --set "coincident_angle_deg=30,coincident_pivot=0.1"

`record` saves per object the merged Gaussians' joint map, birth state, centres and opacities
(the inputs of `discover_parts` inside `reconstruction.postprocess`), the input view each merged
Gaussian came from (the majority view of its voxel) and the GT joints.
`score` reruns `discover_parts` with each setting and prints, per split (single / multi joint),
the share of objects with the right part count, the mean predicted count, the share of predicted
parts seen in more than one state, the share of parts that take >= 90% of their Gaussians from
one input view, the share of GT parts left unmatched (no predicted part of their joint type is
left for them: scored 90° / 1.0), and Ang / Pos as the evaluation protocol computes them
(`eval.protocol.match_to_gt` / `motion_metrics`). Choose on a validation-style store, never the
test split.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np


def record(args):
  from tqdm import tqdm

  from artsplat_jax.data import store
  from artsplat_jax.data.pipeline import load_eval_example
  from artsplat_jax.eval.protocol import gt_joints
  from artsplat_jax.infer import predict, reconstruction
  from artsplat_jax.infer.post_options import post_config

  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  names = store.read_manifest(args.data)["splits"][args.split][: args.limit or None]
  model = predict.load_model(args.checkpoint)
  post = post_config({})
  seen = {}
  real, real_merge = reconstruction.discover_parts, reconstruction.voxel_merge

  def spy(joint_map, state, num_states, weights=None, config=None, positions=None):
    seen.update(jm=joint_map, state=state, s=num_states, w=weights, pos=positions)
    return real(joint_map, state, num_states, weights=weights, config=config, positions=positions)

  def merge_spy(points, features, conf, voxel_size, group=None, valid=None):
    # one more feature: the frame (state-major input view) of every pixel; frames are
    # contiguous blocks of H*W pixels in postprocess's flattening
    frame = (np.arange(points.shape[0]) // (points.shape[0] // seen["frames"]))[:, None]
    res = real_merge(points, [*features, frame.astype(np.float32)], conf, voxel_size, group, valid)
    seen["view"] = np.rint(res.features[-1][:, 0]).astype(np.int64)
    return dataclasses.replace(res, features=res.features[:-1])

  # the one call site of each, inside postprocess
  reconstruction.discover_parts, reconstruction.voxel_merge = spy, merge_spy
  try:
    for name in tqdm(names, desc="record", unit="obj"):
      ex = load_eval_example(args.data, name, args.split)
      seen["frames"] = int(np.prod(np.shape(ex["images"])[:2]))
      predict.reconstruct_images(model, ex["images"], post)
      gts = gt_joints(ex)
      np.savez_compressed(
        out / f"{name}.npz",
        joint_map=seen["jm"],
        state=seen["state"],
        num_states=seen["s"],
        weights=seen["w"],
        positions=seen["pos"],
        view=seen["view"],
        gt_type=np.array([j.joint_type for _, j in gts], np.int64),
        gt_axis=np.array([j.axis for _, j in gts], np.float64).reshape(-1, 3),
        gt_pivot=np.array([j.pivot for _, j in gts], np.float64).reshape(-1, 3),
        gt_values=np.array([j.values for _, j in gts], np.float64).reshape(len(gts), -1),
      )
  finally:
    reconstruction.discover_parts, reconstruction.voxel_merge = real, real_merge


def _parse(setting: str) -> dict:
  out = {}
  for item in filter(None, setting.split(",")):
    k, v = item.split("=", 1)
    out[k.strip()] = v.strip()
  return out


def score(args):
  from artsplat_jax.eval.matching import JointSpec, match_parts
  from artsplat_jax.infer.parts import discover_parts
  from artsplat_jax.infer.post_options import post_config

  files = sorted(Path(args.replay).glob("*.npz"))
  if not files:
    raise SystemExit(f"no recordings (*.npz) in {args.replay}")
  rows = []
  for setting in args.set:
    cfg = post_config({f"parts.{k}": v for k, v in _parse(setting).items()}).parts
    per = {"single": [], "multi": []}
    for f in files:
      d = np.load(f)
      seg = discover_parts(
        d["joint_map"],
        d["state"],
        int(d["num_states"]),
        weights=d["weights"],
        config=cfg,
        positions=d["positions"],
      )
      gts = [
        JointSpec(int(t), a, p, v)
        for t, a, p, v in zip(d["gt_type"], d["gt_axis"], d["gt_pivot"], d["gt_values"])
      ]
      preds = [
        JointSpec(p.joint_type, np.asarray(p.axis), np.asarray(p.pivot), np.asarray(p.values))
        for p in seg.parts
      ]
      m = match_parts(preds, gts)
      rev = [i for i, g in enumerate(gts) if g.joint_type == 1]
      multi_state = [np.unique(d["state"][seg.labels == p.index]).size > 1 for p in seg.parts]
      one_view = [  # recordings without the view (older ones) give NaN
        np.bincount(d["view"][seg.labels == p.index]).max() >= 0.9 * p.support
        for p in seg.parts
        if "view" in d
      ]
      per["single" if len(gts) == 1 else "multi"].append(
        dict(
          ok=len(preds) == len(gts),
          n=len(preds),
          both=float(np.mean(multi_state)) if multi_state else float("nan"),
          one_view=float(np.mean(one_view)) if one_view else float("nan"),
          ang=float(np.mean(m.ang)),
          pos=float(np.mean(m.pos[rev])) if rev else float("nan"),
          # GT parts left without a partner of their joint type (scored 90° / 1.0)
          unmatched=len(m.unmatched_gt),
          n_gt=len(gts),
        )
      )
    for split, rs in per.items():
      if rs:
        rows.append(
          dict(
            setting=setting or "default",
            split=split,
            objects=len(rs),
            right=float(np.mean([r["ok"] for r in rs])),
            n_pred=float(np.mean([r["n"] for r in rs])),
            both_states=float(np.nanmean([r["both"] for r in rs])),
            one_view=float(np.nanmean([r["one_view"] for r in rs])),
            ang=float(np.mean([r["ang"] for r in rs])),
            pos=float(np.nanmean([r["pos"] for r in rs])),
            unmatched_gt=sum(r["unmatched"] for r in rs) / max(sum(r["n_gt"] for r in rs), 1),
          )
        )
  print(
    "| setting | split | objects | parts right | mean #pred | parts in >1 state | "
    "parts from 1 view | GT parts unmatched | Ang_m | Pos_m |"
  )
  print("|---|---|---|---|---|---|---|---|---|---|")
  for r in rows:
    print(
      f"| {r['setting']} | {r['split']} | {r['objects']} | {100 * r['right']:.0f}% | "
      f"{r['n_pred']:.1f} | {100 * r['both_states']:.0f}% | {100 * r['one_view']:.0f}% | "
      f"{100 * r['unmatched_gt']:.0f}% | {r['ang']:.1f} | {r['pos']:.3f} |"
    )
  if args.json:
    Path(args.json).write_text(json.dumps(rows, indent=1))


def main():
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  sub = ap.add_subparsers(dest="cmd", required=True)
  r = sub.add_parser("record")
  r.add_argument("--data", required=True)
  r.add_argument("--split", default="test")
  r.add_argument("--checkpoint", default=None, help="model folder (default: the bundled one)")
  r.add_argument("--out", required=True)
  r.add_argument("--limit", type=int, default=0)
  s = sub.add_parser("score")
  s.add_argument("replay")
  s.add_argument("--set", action="append", default=[], help="k=v,k=v of PartConfig fields")
  s.add_argument("--json", default=None)
  args = ap.parse_args()
  if args.cmd == "score" and not args.set:
    args.set = [""]
  (record if args.cmd == "record" else score)(args)


if __name__ == "__main__":
  main()
