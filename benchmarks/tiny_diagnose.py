"""Where the shipped tiny model's novel-view error comes from (issue 8's "what limits it").

  JAX_PLATFORMS=cpu python benchmarks/tiny_diagnose.py --data /work/data_cache/proc112_aa \
      --limit 10 --out docs/results/tiny_eval/diagnose.json

Per held-out eval object (2 states × 4 input views, 12 target views per state), with the
bundled model (or `--checkpoint`):
  * cameras: rotation error (deg) and camera-centre error (normalized units) of input views
    1–7 against GT in the canonical frame (view 0 is the frame, exact by construction), and the
    rotation error of the trivial guess "every camera is camera 0" for scale;
  * depth: AbsRel over foreground pixels, raw and after one median scale per object;
  * PSNR at the target views of each state from that state's own per-pixel Gaussians
    (no articulation, no merge), with their means taken three ways:
      model   unproject(predicted depth, predicted cameras)  — what the model gives;
      gt_cam  unproject(predicted depth, GT cameras)         — the pose error removed;
      gt_geo  GT points (GT depth, GT cameras)               — only the model's colours,
              scales, rotations and opacities left;
    plus `white`, the PSNR of an empty (all-white) render, the floor any render must beat;
    `model_opaque` / `gt_geo_opaque` (model / gt_geo on the foreground with every opacity 0.99:
    what the model's half-transparent splats cost or save on either geometry); `discs`, the
    oracle's pixel-footprint discs (`infer.oracle.oracle_predictions`: GT geometry, the input
    colours, opacity 1) built at the model's input resolution, what any per-pixel model fed
    those frames could reach, and `discs_full`, the same from the store's own frames.
Comparing the columns says whether cameras, depth or appearance limit the renders. A model
below the store's resolution sees its frames box-filtered (`predict.fit_to_model`), its per-pixel
columns use the GT at that resolution, and renders take the protocol's dilation
(`rendering.grid_eps2d`: EPS2D·k²).
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _rot_err_deg(Ra, Rb):
  c = (np.trace(Ra @ Rb.T) - 1.0) / 2.0
  return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def diagnose_object(model, ex):
  import jax

  from artsplat_jax.data import resample
  from artsplat_jax.data.example import world_points
  from artsplat_jax.eval.metrics import psnr
  from artsplat_jax.geometry import camera_centers
  from artsplat_jax.infer import predict as P
  from artsplat_jax.infer.oracle import ORACLE_EPS2D, oracle_predictions
  from artsplat_jax.infer.rendering import render_gaussians
  from artsplat_jax.splat import EPS2D

  # a model below the store's resolution sees box-filtered inputs (predict.fit_to_model): its
  # per-pixel outputs are compared with the inputs' GT at that resolution
  images, _, k = P.fit_to_model(ex["images"], model.cfg)
  preds = P.predict(model, images)
  H, W = ex["target_images"].shape[2:4]  # targets render at the example's frame size
  gd, K = np.asarray(ex["depth"], np.float32), np.asarray(ex["intrinsics"], np.float32)
  if k > 1:
    _, gd, _, K = resample.downsample_frames(ex["images"], gd, np.zeros(gd.shape, int), K, k)
  fg = np.asarray(ex["mask"], bool) if k == 1 else gd > 0
  pE, gE = np.asarray(preds.extrinsics), np.asarray(ex["extrinsics"])
  S, V = gE.shape[:2]
  rot = [_rot_err_deg(pE[s, v, :, :3], gE[s, v, :, :3]) for s in range(S) for v in range(V)][1:]
  # the same error for the trivial guess "every camera is camera 0" (identity rotation)
  rot0 = [_rot_err_deg(np.eye(3), gE[s, v, :, :3]) for s in range(S) for v in range(V)][1:]
  cen = np.linalg.norm(np.asarray(camera_centers(pE) - camera_centers(gE)), axis=-1).reshape(-1)[1:]
  pd = np.asarray(preds.depth)
  ratio = np.median(gd[fg] / np.maximum(pd[fg], 1e-6))
  absrel = float(np.mean(np.abs(pd[fg] - gd[fg]) / gd[fg]))
  absrel_s = float(np.mean(np.abs(ratio * pd[fg] - gd[fg]) / gd[fg]))

  g = preds.gaussians
  # predicted depth (> 0 everywhere: exp activation) placed by the GT cameras
  means = dict(
    model=np.asarray(g.means), gt_cam=world_points(pd, gE, K), gt_geo=world_points(gd, gE, K)
  )
  out = dict(
    name=ex["object_name"],
    rot_err_deg=float(np.mean(rot)),
    rot_err_identity_deg=float(np.mean(rot0)),
    centre_err=float(np.mean(cen)),
    depth_absrel=absrel,
    depth_absrel_scaled=absrel_s,
    depth_scale=float(ratio),
  )
  tgt = ex["target_images"].reshape((-1, H, W, 3))
  eps = EPS2D * k**2  # the protocol's dilation (rendering.grid_eps2d at k-times finer pixels)
  out["psnr_white"] = float(np.mean(psnr(np.ones_like(tgt), tgt)))

  def oracle_discs(points, mask, depth, Ks, rgb):
    """The oracle's footprint discs (`infer.oracle.oracle_predictions`) of frames [S, V, ...]
    at their own resolution (its joint map is not used here)."""
    frames = dict(images=rgb, points=points, mask=mask, depth=depth, extrinsics=gE)
    frames.update(intrinsics=Ks, joint_map=np.zeros(mask.shape + (11,), np.float32))
    return oracle_predictions(frames)["gaussians"]

  full_depth = np.asarray(ex["depth"], np.float32)
  full_K = np.asarray(ex["intrinsics"], np.float32)
  full_fg = full_depth > 0
  discs = oracle_discs(means["gt_geo"], fg, gd, K, images)
  discs_full = oracle_discs(
    world_points(full_depth, gE, full_K), full_fg, full_depth, full_K, ex["images"]
  )
  vals = {k: [] for k in (*means, "model_opaque", "gt_geo_opaque", "discs", "discs_full")}
  for s in range(S):
    keep = fg[s].reshape(-1)
    renders = []
    for key, m in means.items():
      gs = jax.tree.map(np.asarray, g.take(s).replace(means=m[s])).flatten()
      if key == "gt_geo":  # GT points exist on the foreground only
        gs = gs.take(keep)
      renders.append((key, gs, eps))
      if key in ("model", "gt_geo"):  # the same splats on the foreground, opaque
        fg_gs = gs if key == "gt_geo" else gs.take(keep)
        opaque = fg_gs.replace(opacities=np.full_like(fg_gs.opacities, 0.99))
        renders.append((f"{key}_opaque", opaque, eps))
    renders.append(("discs", discs.take(s).flatten().take(keep), ORACLE_EPS2D))
    full_keep = full_fg[s].reshape(-1)
    renders.append(("discs_full", discs_full.take(s).flatten().take(full_keep), ORACLE_EPS2D))
    for key, gs, e in renders:
      r = render_gaussians(
        gs, ex["target_extrinsics"][s], ex["target_intrinsics"][s], H, W, eps2d=e
      )
      vals[key] += psnr(r["color"], ex["target_images"][s]).tolist()
  out.update({f"psnr_{k}": float(np.mean(v)) for k, v in vals.items()})
  return out


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--data", required=True, help="an eval store (built with the eval layout)")
  p.add_argument("--split", default="test")
  p.add_argument("--limit", type=int, default=10)
  p.add_argument("--checkpoint", default=None, help="default: the bundled tiny model")
  p.add_argument("--out", default="docs/results/tiny_eval/diagnose.json")
  args = p.parse_args(argv)
  from artsplat_jax.data import pipeline, store
  from artsplat_jax.infer import predict as P

  model = P.load_model(args.checkpoint)
  n = min(args.limit, len(store.read_manifest(args.data)["splits"][args.split]))
  rows = []
  for i in range(n):
    ex = pipeline.load_eval_example(args.data, i, args.split)
    t0 = time.perf_counter()
    r = diagnose_object(model, ex)
    rows.append(r)
    print(
      json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()})
      + f"  ({time.perf_counter() - t0:.1f} s)",
      flush=True,
    )
  keys = [k for k in rows[0] if k != "name"]
  mean = {k: float(np.mean([r[k] for r in rows])) for k in keys}
  print("mean over", n, "objects:", json.dumps({k: round(v, 3) for k, v in mean.items()}))
  Path(args.out).parent.mkdir(parents=True, exist_ok=True)
  Path(args.out).write_text(
    json.dumps(
      dict(
        data=args.data,
        split=args.split,
        checkpoint=args.checkpoint or "bundled",
        objects=rows,
        mean=mean,
        date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
      ),
      indent=1,
    )
  )


if __name__ == "__main__":
  main()
