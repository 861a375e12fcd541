"""Are the tiny model's large camera errors viewpoint flips, and can cross-view consistency pick
the right mode? Record the model's per-frame cameras once, then score choices offline.

  # 1. record (one forward per object; a few seconds each on 2 cores)
  python benchmarks/diagnostics/view_flips.py record --data /work/data_cache/val_aa \
      --split test --checkpoint artsplat_jax/assets/tiny --out /work/flips/val_aa
  # 2. score: per-frame rotation error of the model's cameras and of the chosen ones
  python benchmarks/diagnostics/view_flips.py score /work/flips/val_aa [/work/flips/val_bb]
  # 3. bins: the viewpoint bins read alone or with the relative bins (`relbins` models)
  python benchmarks/diagnostics/view_flips.py bins /work/flips/val_aa [/work/flips/val_bb]

`record` saves per object the model-resolution images and foreground masks, the predicted depth,
intrinsics, object-frame cameras and viewpoint-bin logits, and the GT cameras (camera 0 frame).
`score` prints the mean per-frame rotation error (deg, frames 1..7 as `eval.protocol`'s
`camera_metrics`), the share of frames off by more than 60 deg, with the model's cameras and with
`select_views` below (a choice of each frame's azimuth mode by free-space consistency of the
predicted depth maps), and how often the assignment nearest the GT cameras ("oracle offsets")
is the more consistent one, i.e. whether the criterion can tell flips at all.

Finding (session 12, bundled model, val_aa + val_bb, 50 objects): 11% of the frames are off by
more than 60 deg (quarter and half turns of near-symmetric objects), but the criterion cannot
tell them: even the model's mostly right cameras leave 25-30% of each view's points contradicted
by another view, and the oracle offsets are the more consistent assignment on 3 of the 9 objects
with flips (1 of 9 without the silhouette tolerance); choosing by it raises the mean error
from 19.6 to 72-80 deg. Not part of the package (benchmarks/RESULTS.md, session 12).
`bins` (same stores, the `relbins` model of session 12 after 6000 camera-group steps): its
relative head says the azimuth to frame 0 within one bin for 34.6% of the frames, the
differences of the absolute bins for 79.1%; read jointly with it the cameras are 19.2 deg off,
read from the absolute bins alone 12.4 deg. Session 13 (the render stage with the relative head
as an auxiliary, `relbins+relaux`, trunk trained): the head's relative cross-entropy falls from
chance (3.58) to ~2.9 in 2000 steps, yet on val_aa + val_bb + val_cc it says the relative
azimuth within one bin for only 29% of the frames at step 6000 (absolute-bin differences 80%),
and the joint reading stays worse than the bins alone (25.3 against 14.6 deg).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
from pathlib import Path

import jax.numpy as jnp
import numpy as np

DEFAULT_OFFSETS_DEG = (0.0, 90.0, 180.0, 270.0)
# Exhaustive search up to this many assignments (4 offsets, 8 frames: 4^7 = 16384).
_MAX_EXHAUSTIVE = 1_000_000


@dataclasses.dataclass
class ViewSelection:
  """offsets [N] index into offsets_deg per frame (state-major; frame 0 is always 0);
  object_extrinsics [S, V, 3, 4] the chosen object-frame cameras; extrinsics [S, V, 3, 4] the
  same relative to frame 0 (frame 0 = [I | 0]); violation: the chosen total, violation_model:
  the model's (all offsets 0)."""

  offsets: np.ndarray
  offsets_deg: tuple
  object_extrinsics: np.ndarray
  extrinsics: np.ndarray
  violation: float
  violation_model: float


# Host-side float64 wrappers of the package's camera geometry (geometry.camera / rotation).


def _rz(deg):
  """Rotation [3, 3] by deg about the object's vertical axis z."""
  from artsplat_jax.geometry import rodrigues

  return _f64(rodrigues(jnp.array([0.0, 0.0, 1.0]), jnp.radians(jnp.asarray(deg, jnp.float32))))


def _f64(x):
  return np.asarray(x, np.float64)


def _w2c_from_encoding(enc):
  """[N, 9] VGGT pose encodings -> w2c [N, 3, 4] (the intrinsics, unused, need no image size)."""
  from artsplat_jax.geometry import pose_encoding_to_extri_intri

  return _f64(pose_encoding_to_extri_intri(jnp.asarray(enc, jnp.float32), 1, 1)[0])


def _relative_to_first(E):
  """w2c [N, 3, 4] -> E_i E_0⁻¹ [N, 3, 4]."""
  from artsplat_jax.geometry import compose_extrinsics, invert_extrinsics

  E = jnp.asarray(E, jnp.float32)
  return _f64(compose_extrinsics(E, invert_extrinsics(E[:1])))


def _camera_points(depth, K):
  """[H, W] z-depth, [3, 3] K -> camera-frame points [H, W, 3] (VGGT integer pixel grid)."""
  from artsplat_jax.geometry import depth_to_camera_points

  return _f64(depth_to_camera_points(jnp.asarray(depth, jnp.float32), jnp.asarray(K, jnp.float32)))


def _violation(X, E_j, K_j, depth_j, mask_j, tau):
  """mask_j: the pixels where a point may land (the foreground, grown by the silhouette
  tolerance); depth_j: the surface depth there (the least over the tolerance window)."""
  return _violation_impl(X, E_j, K_j, depth_j, mask_j, tau)


def _violation_impl(X, E_j, K_j, depth_j, mask_j, tau):
  """Share of world points X [P, 3] that camera j contradicts: in front of its surface by more
  than tau (relative depth) or over its backdrop, among the points that land in its image in
  front of the camera. Points outside its view count as agreeing (nothing to check)."""
  if X.shape[0] == 0:
    return 0.0
  pc = X @ E_j[:, :3].T + E_j[:, 3]
  z = pc[:, 2]
  H, W = depth_j.shape
  front = z > 1e-6
  zs = np.where(front, z, 1.0)
  u = np.rint(K_j[0, 0] * pc[:, 0] / zs + K_j[0, 2]).astype(np.int64)
  v = np.rint(K_j[1, 1] * pc[:, 1] / zs + K_j[1, 2]).astype(np.int64)
  inside = front & (u >= 0) & (u < W) & (v >= 0) & (v < H)
  ui, vi = u[inside], v[inside]
  bad = ~mask_j[vi, ui] | (z[inside] < depth_j[vi, ui] * (1.0 - tau))
  return float(np.count_nonzero(bad)) / X.shape[0]


def select_views(
  enc_object,
  logits_az,
  logits_el,
  depth,
  intrinsics,
  masks,
  offsets_deg=DEFAULT_OFFSETS_DEG,
  tau: float = 0.1,
  tolerance_px: int = 2,
  min_gain: float = 0.05,
  max_points: int = 1500,
  seed: int = 0,
  forced=None,
) -> ViewSelection:
  """Choose each frame's azimuth mode by free-space consistency (module doc).

  Args:
    enc_object: [S, V, 9] the head's object-frame pose encodings (last iteration; with viewpoint
      bins its rotation is the bins' reading).
    logits_az, logits_el: [S, V, A], [S, V, E] viewpoint-bin logits (unused by the score; kept
      so callers pass the whole camera reading; None is accepted).
    depth: [S, V, H, W] predicted z-depth; intrinsics [S, V, 3, 3] (VGGT pixel convention).
    masks: [S, V, H, W] bool foreground (the pixels whose depth is the object's).
    offsets_deg: azimuth offsets tried per frame (the first must be 0, the model's choice).
    tau: relative depth margin before a point counts as in front of another view's surface.
    min_gain: the least drop of total violation (summed pair shares) that changes the model's
      cameras.
    max_points: foreground pixels sampled per frame (deterministic with `seed`).
  Returns: ViewSelection.
  """
  del logits_az, logits_el
  enc = np.asarray(enc_object, np.float64)
  S, V = enc.shape[:2]
  N = S * V
  if float(offsets_deg[0]) != 0.0:
    raise ValueError(f"select_views: offsets_deg must start with 0, got {offsets_deg}")
  depth = np.asarray(depth, np.float64).reshape((N,) + np.shape(depth)[2:])
  K = np.asarray(intrinsics, np.float64).reshape(N, 3, 3)
  masks = np.asarray(masks, bool).reshape(depth.shape)
  if depth.ndim != 3:
    raise ValueError(f"select_views: depth must be [S, V, H, W], got {np.shape(depth)}")
  E = _w2c_from_encoding(enc.reshape(N, 9))
  from scipy import ndimage

  r = int(tolerance_px)
  if r > 0:
    foot = np.ones((2 * r + 1, 2 * r + 1), bool)
    grown = np.stack([ndimage.binary_dilation(m, foot) for m in masks])
    big = np.where(masks, depth, np.inf)
    near = np.stack([ndimage.minimum_filter(b, footprint=foot, mode="nearest") for b in big])
  else:
    grown, near = masks, np.where(masks, depth, np.inf)
  rng = np.random.default_rng(seed)
  pts = []
  for n in range(N):
    P = _camera_points(depth[n], K[n])[masks[n] & (depth[n] > 0)]
    if P.shape[0] > max_points:
      P = P[rng.choice(P.shape[0], max_points, replace=False)]
    pts.append(P)
  nk = len(offsets_deg)
  cams = np.empty((N, nk, 3, 4))
  for n in range(N):
    for k, d in enumerate(offsets_deg):
      cams[n, k, :, :3] = E[n, :, :3] @ _rz(d).T
      cams[n, k, :, 3] = E[n, :, 3]
  # world points of frame n under offset k: R'^T (P - t)
  world = [[(pts[n] - cams[n, k, :, 3]) @ cams[n, k, :, :3] for k in range(nk)] for n in range(N)]
  # C[i, j, a, b]: violations of i's points (offset a) in j (offset b) plus the reverse
  C = np.zeros((N, N, nk, nk))
  for i, j in itertools.combinations(range(N), 2):
    for a in range(nk if i else 1):
      for b in range(nk):
        C[i, j, a, b] = _violation(world[i][a], cams[j, b], K[j], near[j], grown[j], tau) + (
          _violation(world[j][b], cams[i, a], K[i], near[i], grown[i], tau)
        )
  pairs = list(itertools.combinations(range(N), 2))

  def total(assign):  # assign [M, N] -> [M]
    return sum(C[i, j, assign[:, i], assign[:, j]] for i, j in pairs)

  model = np.zeros((1, N), np.int64)
  if forced is not None:  # score a given assignment (diagnostics)
    best = np.asarray(forced, np.int64).reshape(1, N)
  elif nk ** (N - 1) <= _MAX_EXHAUSTIVE:
    grid = np.array(list(itertools.product(range(nk), repeat=N - 1)), np.int64).reshape(-1, N - 1)
    assign = np.concatenate([np.zeros((grid.shape[0], 1), np.int64), grid], 1)
    scores = total(assign)
    best = assign[int(np.argmin(scores))][None]
  else:  # coordinate descent from the model's choice
    best = model.copy()
    for _ in range(10):
      changed = False
      for n in range(1, N):
        trial = np.repeat(best, nk, 0)
        trial[:, n] = np.arange(nk)
        k = int(np.argmin(total(trial)))
        changed |= k != best[0, n]
        best[0, n] = k
      if not changed:
        break
  v_model, v_best = float(total(model)[0]), float(total(best)[0])
  if forced is None and v_model - v_best < min_gain:
    best, v_best = model, v_model
  chosen = cams[np.arange(N), best[0]]
  return ViewSelection(
    offsets=best[0],
    offsets_deg=tuple(float(d) for d in offsets_deg),
    object_extrinsics=chosen.reshape(S, V, 3, 4).astype(np.float32),
    extrinsics=_relative_to_first(chosen).reshape(S, V, 3, 4).astype(np.float32),
    violation=v_best,
    violation_model=v_model,
  )


def record(args):
  from tqdm import tqdm

  from artsplat_jax.data import store
  from artsplat_jax.data.pipeline import load_eval_example
  from artsplat_jax.infer import predict
  from artsplat_jax.infer.background import foreground_masks

  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  names = store.read_manifest(args.data)["splits"][args.split][: args.limit or None]
  model = predict.load_model(args.checkpoint)
  for name in tqdm(names, desc="record", unit="obj"):
    ex = load_eval_example(args.data, name, args.split)
    imgs, _, _ = predict.fit_to_model(ex["images"], model.cfg)
    p = predict.predict(model, imgs)
    np.savez_compressed(
      out / f"{name}.npz",
      images=np.asarray(imgs, np.float32),
      masks=foreground_masks(np.asarray(imgs)),
      depth=np.asarray(p.depth).reshape(np.shape(imgs)[:-1]),
      intrinsics=np.asarray(p.intrinsics),
      extrinsics=np.asarray(p.extrinsics),
      enc_object=np.asarray(p.pose_enc_object_list[-1]),
      logits_az=np.asarray(p.view_logits_az),
      logits_el=np.asarray(p.view_logits_el),
      **({} if p.view_logits_rel is None else {"logits_rel": np.asarray(p.view_logits_rel)}),
      gt_extrinsics=np.asarray(ex["extrinsics"], np.float32),
    )


def _rot_err(pred, gt):
  from artsplat_jax.geometry import rotation_angle

  pred = np.asarray(pred, np.float64).reshape(-1, 3, 4)[1:, :, :3]
  gt = np.asarray(gt, np.float64).reshape(-1, 3, 4)[1:, :, :3]
  return np.degrees(np.asarray(rotation_angle(pred, gt), np.float64))


def _parse(setting: str) -> dict:
  out = {}
  for item in filter(None, setting.split(",")):
    k, v = item.split("=", 1)
    out[k.strip()] = float(v)
  return out


def _oracle_offsets(d, offsets_deg=DEFAULT_OFFSETS_DEG):
  """Per frame the offset whose camera (relative to frame 0) is nearest the GT one."""
  E = _w2c_from_encoding(d["enc_object"].reshape(-1, 9))
  best = [0]
  for n in range(1, E.shape[0]):
    errs = []
    for deg in offsets_deg:
      E2 = E.copy()
      E2[n, :, :3] = E[n, :, :3] @ _rz(deg).T
      errs.append(_rot_err(_relative_to_first(E2), d["gt_extrinsics"])[n - 1])
    best.append(int(np.argmin(errs)))
  return np.array(best)


def score(args):
  files = sorted(f for d in args.recordings for f in Path(d).glob("*.npz"))
  if not files:
    raise SystemExit(f"no recordings (*.npz) in {args.recordings}")
  print(
    "| setting | frames | rot° model | >60° model | rot° chosen | >60° chosen | changed "
    "| oracle offsets more consistent |"
  )
  print("|---|---|---|---|---|---|---|---|")
  for setting in args.set:
    kw = _parse(setting)
    e0, e1, changed, flipped, told = [], [], 0, 0, 0
    for f in files:
      d = np.load(f)
      inputs = (d["enc_object"], d["logits_az"], d["logits_el"], d["depth"], d["intrinsics"])
      sel = select_views(*inputs, d["masks"], **kw)
      e0.append(_rot_err(d["extrinsics"], d["gt_extrinsics"]))
      e1.append(_rot_err(sel.extrinsics, d["gt_extrinsics"]))
      changed += int(np.count_nonzero(sel.offsets))
      oracle = _oracle_offsets(d)
      if oracle.any():
        flipped += 1
        forced = select_views(*inputs, d["masks"], forced=oracle, **kw)
        told += int(forced.violation < forced.violation_model)
    e0, e1 = np.concatenate(e0), np.concatenate(e1)
    print(
      f"| {setting or 'defaults'} | {e0.size} | {e0.mean():.1f} | {np.mean(e0 > 60):.1%} | "
      f"{e1.mean():.1f} | {np.mean(e1 > 60):.1%} | {changed} | {told} of {flipped} |"
    )


def _bins_extrinsics(d, logits_az):
  """Relative cameras [N, 3, 4] of azimuth logits [N, A] read with the recorded elevation logits
  and head translations (as the model composes them)."""
  from artsplat_jax.geometry import rotmat_to_quat, wxyz_to_xyzw
  from artsplat_jax.geometry.view_bins import bins_to_rotation

  el = d["logits_el"].reshape(-1, d["logits_el"].shape[-1])
  R = bins_to_rotation(jnp.asarray(logits_az), jnp.asarray(el))
  enc = d["enc_object"].reshape(-1, 9).copy()
  enc[:, 3:7] = np.asarray(wxyz_to_xyzw(rotmat_to_quat(R)))
  return _relative_to_first(_w2c_from_encoding(enc))


def bins(args):
  """Rotation error of the model's cameras, of its viewpoint bins read alone, and of them read
  jointly with the relative bins (when recorded); and how often each says the azimuth of frame
  n relative to frame 0 within one bin (10 deg for 36 bins)."""
  from artsplat_jax.geometry import view_bins as vb

  files = sorted(f for d in args.recordings for f in Path(d).glob("*.npz"))
  if not files:
    raise SystemExit(f"no recordings (*.npz) in {args.recordings}")
  errs = {"model": [], "bins alone": [], "bins + relative": []}
  hits = {"bins alone": [], "relative head": []}
  for f in files:
    d = np.load(f)
    A = d["logits_az"].shape[-1]
    la = d["logits_az"].reshape(-1, A)
    errs["model"].append(_rot_err(d["extrinsics"], d["gt_extrinsics"]))
    errs["bins alone"].append(_rot_err(_bins_extrinsics(d, la), d["gt_extrinsics"]))
    gt_az, _ = vb.view_angles(jnp.asarray(_gt_object_rotations(d)))
    gt_rel = np.asarray(gt_az[1:] - gt_az[0])
    w = 2 * np.pi / A
    centres = np.asarray(vb.bin_centres(A, 2)[0])
    abs_rel = centres[la.argmax(-1)[1:]] - centres[la.argmax(-1)[0]]
    hits["bins alone"].append(np.abs(np.angle(np.exp(1j * (abs_rel - gt_rel)))) <= w * 1.01)
    if "logits_rel" in d:
      lr = d["logits_rel"].reshape(-1, A)
      joint = np.asarray(vb.combine_relative_bins(jnp.asarray(la), jnp.asarray(lr)))
      errs["bins + relative"].append(_rot_err(_bins_extrinsics(d, joint), d["gt_extrinsics"]))
      rel = lr.argmax(-1)[1:] * w
      hits["relative head"].append(np.abs(np.angle(np.exp(1j * (rel - gt_rel)))) <= w * 1.01)
  print("| cameras read from | frames | rot° | >60° |")
  print("|---|---|---|---|")
  for k, v in errs.items():
    if v:
      e = np.concatenate(v)
      print(f"| {k} | {e.size} | {e.mean():.1f} | {np.mean(e > 60):.1%} |")
  for k, v in hits.items():
    if v:
      print(f"relative azimuth to frame 0 within one bin, {k}: {np.mean(np.concatenate(v)):.1%}")


def _gt_object_rotations(d):
  """GT rotations [N, 3, 3] in the frame of the recorded object-frame cameras: the GT relative
  cameras composed with frame 0's recorded object-frame camera (so frame 0's azimuth is the
  model's and the others' are GT relative to it)."""
  E0 = _w2c_from_encoding(d["enc_object"].reshape(-1, 9))[0]
  gt = np.asarray(d["gt_extrinsics"], np.float64).reshape(-1, 3, 4)
  return gt[:, :, :3] @ E0[:, :3]


def main(argv=None):
  ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  sub = ap.add_subparsers(dest="cmd", required=True)
  r = sub.add_parser("record")
  r.add_argument("--data", required=True)
  r.add_argument("--split", default="test")
  r.add_argument("--checkpoint", default=None)
  r.add_argument("--out", required=True)
  r.add_argument("--limit", type=int, default=0)
  b = sub.add_parser("bins")
  b.add_argument("recordings", nargs="+")
  s = sub.add_parser("score")
  s.add_argument("recordings", nargs="+")
  s.add_argument("--set", action="append", default=None)
  a = ap.parse_args(argv)
  if a.cmd == "record":
    record(a)
  elif a.cmd == "bins":
    bins(a)
  else:
    a.set = a.set or [""]
    score(a)


if __name__ == "__main__":
  main()
