"""Evaluation protocol (paper Sec. 4.1 / App. C; formulas in reference/eval_protocol.md).

Per held-out object (2 states x (4 input + 12 target views), `data.pipeline.load_eval_example`):
  * reconstruct from the 8 input images (model or oracle; `evaluate_split`'s reconstruct_fn);
  * motion (`match_to_gt`, `motion_metrics`): predicted parts matched to GT parts by Hungarian
    assignment (`eval.matching`); Ang (deg, sign-invariant) per GT movable part, Pos per GT
    revolute part; unmatched GT parts get the fixed penalties (90 deg, 1.0); the part-count
    error is reported separately;
  * appearance (`appearance_metrics`): PSNR / SSIM of renders of each observed state at its 12
    target views, on white; and `psnr_seen`, the PSNR over the target pixels whose surface some
    input view of that state sees (`eval.visibility`; NaN-free mean over views with such pixels);
  * cameras (`camera_metrics`): geodesic error (deg) of the reconstruction's input-camera
    rotations against the GT ones, over every input frame but image 0 (which defines the
    canonical frame in both), beside the same error of the guess "every camera is camera 0";
  * geometry (`geometry_metrics`): squared Chamfer distances on 10k points per surface.
    Predicted surfaces per part come from TSDF fusion of that part's rendered depth (the other
    parts removed) at the state's 16 cameras (4 input + 12 target); GT surfaces are the GT part
    meshes (area-weighted samples), both in the example's canonical normalized frame. CD-s:
    static base; CD-m: mean over GT movable parts (matched prediction, or the whole prediction
    if unmatched); CD-w: union of all parts. Averaged over the 2 states.
`evaluate_reconstruction` calls the four metric functions in that order and joins their keys.
Aggregates: means over objects, separately for the single-joint and multi-joint splits.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from artsplat_jax.eval.matching import JointSpec, match_parts
from artsplat_jax.eval.meshing import sample_surface, tsdf_fusion
from artsplat_jax.eval.metrics import chamfer, psnr, psnr_masked, ssim
from artsplat_jax.eval.visibility import seen_mask
from artsplat_jax.geometry.gaussians import Gaussians
from artsplat_jax.geometry.joints import MOVING_TYPES, JointType
from artsplat_jax.geometry.rotation import rotation_angle
from artsplat_jax.geometry.surfaces import density_mesh
from artsplat_jax.infer.articulate_recon import articulate_to
from artsplat_jax.infer.reconstruction import Reconstruction
from artsplat_jax.infer.rendering import render_gaussians
from artsplat_jax.splat import EPS2D

__all__ = [
  "EvalConfig",
  "gt_joints",
  "evaluate_reconstruction",
  "match_to_gt",
  "motion_metrics",
  "appearance_metrics",
  "geometry_metrics",
  "camera_metrics",
  "evaluate_split",
  "aggregate",
  "METRICS",
]

METRICS = ("cd_w", "cd_s", "cd_m", "ang", "pos", "psnr", "psnr_seen", "ssim", "rot", "rot_identity")


@dataclasses.dataclass(frozen=True)
class EvalConfig:
  """meshing: "tsdf" (rendered depth fusion, the protocol) or "density" (no renders, faster).
  tsdf_resolution: voxels along the longest side. n_points: surface samples per set.
  geometry: compute the Chamfer distances at all. seed: sampling seed."""

  meshing: str = "tsdf"
  tsdf_resolution: int = 64
  n_points: int = 10000
  geometry: bool = True
  seed: int = 0


def gt_joints(example: dict) -> list:
  """GT movable joints [(part id k, JointSpec)] of an example (rows k >= 1 with part_valid)."""
  out = []
  for k in range(1, len(example["joint_type"])):
    if bool(example["part_valid"][k]) and int(example["joint_type"][k]) in MOVING_TYPES:
      vals = np.asarray(example["joint_value"], float)[:, k] if "joint_value" in example else None
      out.append(
        (
          k,
          JointSpec(
            int(example["joint_type"][k]),
            np.asarray(example["joint_axis"][k], float),
            np.asarray(example["joint_pivot"][k], float),
            vals,
          ),
        )
      )
  return out


def _frame_size(example: dict) -> tuple[int, int]:
  """(H, W) of the example's frames: the GT cameras' intrinsics are in these pixels, so renders
  at GT cameras take this size (not the reconstruction's, which is the model's input size and
  differs when the model runs at a lower resolution, `predict.fit_to_model`)."""
  h, w = np.shape(example["target_images"])[-3:-1]
  if np.shape(example["images"])[-3:-1] != (h, w):
    raise ValueError(
      f"eval example: input frames {np.shape(example['images'])[-3:-1]} and target frames "
      f"{(h, w)} differ in size"
    )
  return int(h), int(w)


def _part_points(
  recon: Reconstruction, g: Gaussians, state: int, cams, cfg: EvalConfig, eps2d: float, rng
) -> list:
  """Surface samples [n, 3] per link (0 = base, k = part k) of the Gaussians g at `state`;
  cams = (extrinsics [N, 3, 4], intrinsics [N, 3, 3], (H, W)) of the GT frames to fuse."""
  ext, Ks, (h, w) = cams
  out = []
  for k in range(len(recon.parts) + 1):
    sel = recon.part == k
    if sel.sum() < 4:
      out.append(np.zeros((0, 3)))
      continue
    gk = g.take(sel)
    if cfg.meshing == "tsdf":
      r = render_gaussians(gk, ext, Ks, h, w, eps2d=eps2d)
      depth = np.where(r["alpha"] > 0.5, r["depth"], 0.0)
      lo, hi = gk.means.min(0), gk.means.max(0)
      pad = 0.1 * (hi - lo) + 1e-3
      mesh = tsdf_fusion(
        depth, ext, Ks, np.stack([lo - pad, hi + pad]), resolution=cfg.tsdf_resolution
      )
    elif cfg.meshing == "density":
      mesh = density_mesh(gk.means, gk.scales, gk.opacities)
    else:
      raise ValueError(f"EvalConfig.meshing must be 'tsdf' or 'density', got {cfg.meshing!r}")
    pts = sample_surface(mesh, cfg.n_points, seed=int(rng.integers(1 << 30)))
    if pts.shape[0] == 0:  # nothing fused (e.g. a sliver): fall back to the centres
      pts = gk.means
    out.append(pts)
  return out


def evaluate_reconstruction(
  recon: Reconstruction,
  example: dict,
  cfg: EvalConfig = EvalConfig(),
  eps2d: float = EPS2D,
  gt_meshes: Callable | None = None,
) -> dict:
  """Metrics of one reconstruction against its eval example (see module docstring): the
  `motion_metrics`, `appearance_metrics`, `geometry_metrics` and `camera_metrics` keys.

  gt_meshes: state -> list[trimesh] per GT link in the canonical frame (default:
    `data.example.gt_part_meshes` when the example names its object folder).
  """
  gts, matching = match_to_gt(recon, example)
  # The reconstruction at each observed state, shared by the renders and the surfaces.
  posed = [articulate_to(recon, float(s)) for s in range(int(example["target_images"].shape[0]))]
  if gt_meshes is None and cfg.geometry and "object_dir" in example:
    from artsplat_jax.data.example import gt_part_meshes

    def gt_meshes(s):
      return gt_part_meshes(example, s)

  res = motion_metrics(recon, gts, matching)
  res.update(appearance_metrics(recon, example, posed, eps2d))
  res.update(geometry_metrics(recon, example, posed, gts, matching, cfg, eps2d, gt_meshes))
  res.update(camera_metrics(recon, example))
  return res


def camera_metrics(recon: Reconstruction, example: dict) -> dict:
  """`rot`: mean geodesic error (deg) of the reconstruction's input-camera rotations against
  the example's GT ones over frames 1..S*V-1 (state-major, as the model sees them; frame 0 is
  the canonical frame, exactly the identity in both); `rot_identity`: the same for the guess
  "every camera is camera 0", the bar a model that learned no cross-view relation sits at;
  `rot_per_frame`: the per-frame errors."""
  pred = np.asarray(recon.extrinsics, np.float64).reshape(-1, 3, 4)[1:, :, :3]
  gt = np.asarray(example["extrinsics"], np.float64).reshape(-1, 3, 4)[1:, :, :3]
  if pred.shape != gt.shape:
    raise ValueError(
      f"camera_metrics: reconstruction has {pred.shape[0] + 1} input cameras, the example "
      f"{gt.shape[0] + 1}"
    )
  if not len(gt):
    return dict(rot=float("nan"), rot_identity=float("nan"), rot_per_frame=[])
  err = np.degrees(np.asarray(rotation_angle(pred, gt), np.float64))
  identity = np.degrees(np.asarray(rotation_angle(np.broadcast_to(np.eye(3), gt.shape), gt)))
  return dict(
    rot=float(err.mean()),
    rot_identity=float(identity.mean()),
    rot_per_frame=[float(x) for x in err],
  )


def match_to_gt(recon: Reconstruction, example: dict):
  """(GT joints `gt_joints(example)`, `matching.Matching` of the predicted parts to them)."""
  gts = gt_joints(example)
  preds = [
    JointSpec(p.joint_type, np.asarray(p.axis), np.asarray(p.pivot), np.asarray(p.values, float))
    for p in recon.parts
  ]
  return gts, match_parts(preds, [j for _, j in gts])


def motion_metrics(recon: Reconstruction, gts: list, matching) -> dict:
  """Part counts, Ang (deg) and Pos per matched GT part and their means, the parts' warnings.

  gts, matching: from `match_to_gt`.
  """
  m = matching
  rev = [i for i, (_, j) in enumerate(gts) if j.joint_type == JointType.REVOLUTE]
  return dict(
    n_gt=len(gts),
    n_pred=len(recon.parts),
    count_ok=len(gts) == len(recon.parts),
    unmatched_gt=len(m.unmatched_gt),
    unmatched_pred=len(m.unmatched_pred),
    ang=float(np.mean(m.ang)) if gts else float("nan"),
    pos=float(np.mean(m.pos[rev])) if rev else float("nan"),
    # Pos is defined for revolute GT joints only: None (JSON null) for the others, so it
    # is not mistaken for a perfect 0.
    ang_per_part=m.ang.tolist(),
    pos_per_part=[float(m.pos[i]) if i in rev else None for i in range(len(gts))],
    warnings=[p.warning for p in recon.parts if p.warning],
  )


def appearance_metrics(recon: Reconstruction, example: dict, posed: list, eps2d: float) -> dict:
  """PSNR / SSIM of renders at every state's target views (posed[s]: the Gaussians at state
  s), `psnr_seen` over the target pixels an input view sees, and the per-view PSNRs."""
  ps, ss, pseen = [], [], []
  h, w = _frame_size(example)
  for s, g in enumerate(posed):
    text, tK = example["target_extrinsics"][s], example["target_intrinsics"][s]
    r = render_gaussians(g, text, tK, h, w, eps2d=eps2d)
    ps += psnr(r["color"], example["target_images"][s]).tolist()
    ss += ssim(r["color"], example["target_images"][s]).tolist()
    if "target_depth" in example:
      seen = seen_mask(
        example["target_depth"][s],
        text,
        tK,
        example["depth"][s],
        example["extrinsics"][s],
        example["intrinsics"][s],
      )
      pseen += psnr_masked(r["color"], example["target_images"][s], seen).tolist()
  seen_ok = [x for x in pseen if np.isfinite(x)]
  return dict(
    psnr=float(np.mean(ps)),
    ssim=float(np.mean(ss)),
    psnr_seen=float(np.mean(seen_ok)) if seen_ok else float("nan"),
    psnr_per_view=[float(x) for x in ps],
  )


def geometry_metrics(
  recon: Reconstruction,
  example: dict,
  posed: list,
  gts: list,
  matching,
  cfg: EvalConfig,
  eps2d: float,
  gt_meshes: Callable | None,
) -> dict:
  """CD-s, CD-m, CD-w averaged over the states (NaN when not computed: cfg.geometry off or no
  GT meshes). Surfaces are sampled with cfg.seed's generator, state by state (prediction's
  parts, then the GT's), so results do not depend on what else was evaluated."""
  rng = np.random.default_rng(cfg.seed)
  cd = {"cd_s": [], "cd_m": [], "cd_w": []}
  for s, g in enumerate(posed):
    if not (cfg.geometry and gt_meshes is not None):
      continue
    text, tK = example["target_extrinsics"][s], example["target_intrinsics"][s]
    cams = (
      np.concatenate([example["extrinsics"][s], text]),
      np.concatenate([example["intrinsics"][s], tK]),
      _frame_size(example),
    )
    pred_pts = _part_points(recon, g, s, cams, cfg, eps2d, rng)
    gt_m = gt_meshes(s)
    gt_pts = [sample_surface(mm, cfg.n_points, seed=int(rng.integers(1 << 30))) for mm in gt_m]
    whole = np.concatenate(pred_pts)
    cd["cd_s"].append(chamfer(pred_pts[0], gt_pts[0]))
    gt_whole = np.concatenate([p for p in gt_pts if len(p)])
    cd["cd_w"].append(chamfer(whole, gt_whole))
    pred_of_gt = {j: i for i, j in matching.pairs}
    per = []
    for gi, (k, _) in enumerate(gts):
      if k >= len(gt_pts) or len(gt_pts[k]) == 0:
        continue
      src = pred_pts[pred_of_gt[gi] + 1] if gi in pred_of_gt else whole
      per.append(chamfer(src, gt_pts[k]))
    if per:
      cd["cd_m"].append(float(np.nanmean(per)))
  return {k: float(np.nanmean(v)) if v else float("nan") for k, v in cd.items()}


def aggregate(results: list) -> dict:
  """Means per split ("single-joint": 1 GT movable part, "multi-joint": >= 2, "all")."""
  splits = {
    "single-joint": [r for r in results if r["n_gt"] == 1],
    "multi-joint": [r for r in results if r["n_gt"] >= 2],
    "all": list(results),
  }
  out = {}
  for name, rs in splits.items():
    if not rs:
      continue
    agg = {"objects": len(rs), "count_accuracy": float(np.mean([r["count_ok"] for r in rs]))}
    for key in METRICS + ("time_reconstruct", "time_eval"):
      vals = np.array([r.get(key, np.nan) for r in rs], float)
      agg[key] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
    out[name] = agg
  return out


def evaluate_split(
  examples, reconstruct_fn: Callable, cfg: EvalConfig = EvalConfig(), progress: bool = True
) -> dict:
  """Evaluate every example: reconstruct_fn(example) -> (Reconstruction, eps2d).

  examples: iterable of eval examples (dicts). Returns dict(objects=[per-object results],
  aggregates=aggregate(...)). Timing: reconstruct (forward + post-processing) and eval apart.
  """
  from tqdm import tqdm

  results = []
  for ex in tqdm(examples, disable=not progress, desc="evaluate", unit="obj"):
    t0 = time.perf_counter()
    recon, eps2d = reconstruct_fn(ex)
    t1 = time.perf_counter()
    r = evaluate_reconstruction(recon, ex, cfg, eps2d=eps2d)
    r.update(
      name=str(ex.get("object_name", len(results))),
      time_reconstruct=t1 - t0,
      time_eval=time.perf_counter() - t1,
      message=recon.message,
    )
    results.append(r)
  return dict(objects=results, aggregates=aggregate(results))
