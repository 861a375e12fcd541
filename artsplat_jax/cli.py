"""The `artsplat` command: reconstruct, evaluate, data, convert-weights, demo, render.

  artsplat reconstruct INPUT_DIR --out OUT           # INPUT_DIR/<state>/<images>
  artsplat reconstruct --images a.png b.png c.png d.png --states A A B B --out OUT
  artsplat evaluate --data ROOT (--oracle | --checkpoint CKPT) --out OUT
  artsplat data --out ROOT --test 20                 # = python -m artsplat_jax.data.build
  artsplat convert-weights --input vggt.safetensors --output CKPT
  artsplat demo --out OUT [--oracle]
  artsplat render OUT --state 0.5 [--azimuth A --elevation E | --camera K] --out img.png
Each sub-command has --help. -q: only warnings, errors and results; -v: also library logs.
reconstruct and demo refuse a non-empty --out unless --overwrite (which replaces only the files
they write there).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import shutil
import sys
import time
import warnings
from pathlib import Path

import numpy as np

__all__ = ["main", "build_parser"]

_VERBOSITY = 0  # -1 quiet, 0 normal, 1 verbose (set by main from -q / -v)
_DEMO_OUTPUTS = ("dataset", "demo_metrics.json")  # what demo writes beside export_all's outputs


def _err(msg: str) -> int:
  print(f"artsplat: error: {msg}", file=sys.stderr)
  return 2


def _say(*args) -> None:
  """Console progress/info lines (silent with -q)."""
  if _VERBOSITY >= 0:
    print(*args, flush=True)


def _show_warning(message, category, filename, lineno, file=None, line=None):
  print(f"artsplat: warning: {message}", file=sys.stderr, flush=True)


def _check_out(path, overwrite: bool = False, owned=None) -> str | None:
  """Refuse an output folder before any work. Returns an error message, or None when `path`
  can be written: it is not a file, its nearest existing ancestor is a writable folder, and
  (when `owned` is given) it is empty or --overwrite was passed (then `_clear_outputs` removes
  the earlier outputs once the inputs have been checked)."""
  out = Path(path)
  if out.exists() and not out.is_dir():
    return f"--out {out} exists and is a file, not a folder; give a folder path"
  anc = out
  while not anc.exists():
    anc = anc.parent
  if not anc.is_dir():
    return f"--out {out}: {anc} is a file, not a folder"
  if not os.access(anc, os.W_OK):
    return f"--out {out}: {anc} is not writable"
  if owned is None or not out.is_dir() or not any(out.iterdir()):
    return None
  if not overwrite:
    return (
      f"--out {out} is not empty; choose an empty or new folder, or pass --overwrite "
      "to replace this command's outputs there (other files are left alone)"
    )
  return None


def _clear_outputs(path, owned) -> None:
  """--overwrite: remove the entries of folder `path` matching the glob patterns `owned` (what
  the command writes), so no earlier run's file is left beside the new ones."""
  out = Path(path)
  if not out.is_dir():
    return
  removed = 0
  for pattern in owned:
    for entry in sorted(out.glob(pattern)):
      if entry.is_dir() and not entry.is_symlink():
        shutil.rmtree(entry)
      else:
        entry.unlink()
      removed += 1
  if removed:
    _say(f"--overwrite: removed {removed} earlier output(s) from {out}")


def _count_outputs(out, owned) -> tuple[int, str]:
  """(number of files, short listing) of the outputs matching `owned` in `out`."""
  out = Path(out)
  total, parts = 0, []
  for pattern in owned:
    for entry in sorted(out.glob(pattern)):
      n = sum(1 for f in entry.rglob("*") if f.is_file()) if entry.is_dir() else 1
      total += n
      parts.append(f"{entry.name}/ ({n} files)" if entry.is_dir() else entry.name)
  return total, ", ".join(parts)


def _post_config(args, base=None):
  """PostConfig of a command: `base` (default: PostConfig() with --voxel-size), then every
  --post KEY=VALUE (`infer.post_options`; unknown keys are a ValueError, i.e. a clean error)."""
  from artsplat_jax.infer.post_options import parse_settings, post_config
  from artsplat_jax.infer.reconstruction import PostConfig

  if base is None:
    base = PostConfig(voxel_size=None if args.voxel_size <= 0 else args.voxel_size)
  return post_config(parse_settings(args.post), base)


def _print_parts(recon) -> None:
  from artsplat_jax.geometry.joints import JointType
  from artsplat_jax.infer.export import motion_note

  if recon.message:
    _say(recon.message)
  for p in recon.parts:
    vals = ", ".join("unseen" if not np.isfinite(v) else f"{v:.4g}" for v in p.values)
    unit = "rad" if p.joint_type == JointType.REVOLUTE else "norm. units"
    _say(
      f"  part {p.index}: {p.type_name:9s} axis {np.round(p.axis, 3).tolist()} "
      f"values [{vals}] {unit}, confidence {p.confidence:.2f}, {p.support} Gaussians"
    )
    if p.warning:
      print(f"    WARNING: {p.warning}", flush=True)
  note = motion_note(recon)
  if note:
    print(f"NOTE: {note}", flush=True)


def cmd_reconstruct(args) -> int:
  from tqdm import tqdm

  from artsplat_jax.infer import export, predict
  from artsplat_jax.infer import images as img_io

  # Everything cheap first (arguments, output folder, checkpoint config, images), so a bad
  # input is refused before the seconds-long model load.
  if args.images and not args.states:
    return _err("--images needs --states (one state label per image)")
  if not args.images and not args.input:
    return _err("give an input folder (one sub-folder per state) or --images/--states")
  if args.size is not None and (args.size <= 0 or args.size % 14):
    return _err(f"--size must be a positive multiple of 14, got {args.size}")
  bad = _check_out(args.out, args.overwrite, export.EXPORT_OUTPUTS)
  if bad:
    return _err(bad)
  post = _post_config(args)
  cfg = predict.read_config(args.checkpoint)
  # The paper runs at 448 (VGGT-1B's pos-embed table is stored for 518); small models at the
  # size they were built for.
  size = args.size or predict.model_resolution(cfg)
  if args.images:
    images, files = img_io.load_labelled_images(args.images, args.states, size)
  else:
    images, files = img_io.load_state_folders(args.input, size)
  predict.check_images(images, cfg, warn_small=False)  # predict() warns later
  # The bar starts once the inputs are read and is cleared when it closes (also on an error),
  # so an error stays one `artsplat: error:` line.
  with tqdm(
    total=4, initial=1, desc="reconstruct", unit="step", disable=args.no_progress, leave=False
  ) as steps:
    model = predict.load_model(args.checkpoint)
    steps.update(1)
    recon, _ = predict.reconstruct_images(
      model, images, post, remove_background=not args.keep_background
    )
    steps.update(1)
    if args.overwrite:
      _clear_outputs(args.out, export.EXPORT_OUTPUTS)
    export.export_all(
      args.out,
      recon,
      images=images,
      files=files,
      gifs=not args.no_gifs,
      urdf_scale=args.metric_scale,
    )
    steps.update(1)
  _say(
    f"{recon.num_gaussians} Gaussians, {len(recon.parts)} moving part(s); post-processing "
    f"{recon.timings['total']:.2f} s, forward {recon.timings['forward']:.2f} s"
  )
  _print_parts(recon)
  n, listing = _count_outputs(args.out, export.EXPORT_OUTPUTS)
  print(f"wrote {n} files to {args.out}: {listing}")
  return 0


def _oracle_fn(args):
  """The oracle's reconstruction function: ORACLE_POST (not --voxel-size) with --post applied."""
  from artsplat_jax.infer.oracle import ORACLE_EPS2D, ORACLE_POST, oracle_predictions
  from artsplat_jax.infer.reconstruction import postprocess

  post = _post_config(args, ORACLE_POST)
  return lambda ex: (postprocess(oracle_predictions(ex), post), ORACLE_EPS2D)


def _model_fn(checkpoint, post):
  """The model's reconstruction function, rendered with the dilation of its own pixel grid
  (`rendering.grid_eps2d`: EPS2D at the reconstruction's size, times the ratio of pixel areas
  at the frames' size, i.e. k² for a model fed k-times box-filtered frames)."""
  from artsplat_jax.infer import predict
  from artsplat_jax.infer.rendering import grid_eps2d

  model = predict.load_model(checkpoint)

  def fn(ex):
    recon = predict.reconstruct_images(model, ex["images"], post)[0]
    h, w = np.shape(ex["images"])[-3:-1]  # the targets share the inputs' frame size
    return recon, grid_eps2d(recon, h, w)

  return fn


def cmd_evaluate(args) -> int:
  from artsplat_jax.data import store
  from artsplat_jax.data.pipeline import load_eval_example
  from artsplat_jax.eval.protocol import EvalConfig, evaluate_split
  from artsplat_jax.eval.report import markdown_table, write_report

  bad = _check_out(args.out)
  if bad:
    return _err(bad)
  if not (Path(args.data) / "manifest.json").is_file():
    return _err(
      f"--data {args.data}: no dataset there (no manifest.json); build one with "
      f"`artsplat data --out {args.data} --test 20 --supersample 3` (see artsplat data --help)"
    )
  names = store.read_manifest(args.data)["splits"].get(args.split, [])
  if not names:
    return _err(f"dataset {args.data} has no objects in split {args.split!r}")
  names = names[: args.limit] if args.limit else names
  fn = _oracle_fn(args) if args.oracle else _model_fn(args.checkpoint, _post_config(args))
  examples = (load_eval_example(args.data, n, args.split) for n in names)
  cfg = EvalConfig(meshing=args.meshing, geometry=not args.no_geometry)
  res = evaluate_split(examples, fn, cfg, progress=not args.no_progress)
  label = "oracle" if args.oracle else f"model {args.checkpoint or 'bundled tiny'}"
  paths = write_report(
    args.out,
    res,
    label,
    meta=dict(
      data=str(args.data),
      split=args.split,
      objects=len(names),
      meshing=args.meshing,
      date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    ),
  )
  print(markdown_table(res["aggregates"], label))
  print(f"wrote {paths['json']} and {paths['markdown']}")
  return 0


def _up_error_deg(recon, ex) -> float:
  """Angle between the reconstruction's estimated up and the renderer's up (its world z) in
  the example's canonical frame."""
  from artsplat_jax.infer.frame import gravity_frame

  gt = np.asarray(ex["world_to_canonical"], np.float64)[:3, :3] @ [0.0, 0.0, 1.0]
  up = gravity_frame(recon)["up"]
  return float(np.degrees(np.arccos(np.clip(up @ gt / np.linalg.norm(gt), -1.0, 1.0))))


def cmd_demo(args) -> int:
  from artsplat_jax import io_json
  from artsplat_jax.data import build
  from artsplat_jax.data.pipeline import load_eval_example
  from artsplat_jax.eval.protocol import EvalConfig, evaluate_reconstruction
  from artsplat_jax.infer import export, predict

  if args.size <= 0 or args.size % 14:
    return _err(f"--size must be a positive multiple of 14, got {args.size}")
  owned = export.EXPORT_OUTPUTS + _DEMO_OUTPUTS
  bad = _check_out(args.out, args.overwrite, owned)
  if bad:
    return _err(bad)
  post = _post_config(args)
  if args.oracle:
    fn = _oracle_fn(args)
  else:
    try:
      fn = _model_fn(args.checkpoint, post)
    except predict.MissingCheckpointError as e:
      return _err(f"{e}\n  (try: artsplat demo --oracle)")
  out = Path(args.out)
  root = out / "dataset"
  if args.overwrite:  # now, before the build: it would reuse an earlier dataset/ object
    _clear_outputs(out, owned)
  _say(
    f"generating a procedural {args.category} (seed {args.seed}) and rendering 2 states x "
    f"(4 input + 12 target) views at {args.size}^2 ..."
  )
  argv = [
    "--out",
    str(root),
    "--test",
    "1",
    "--categories",
    args.category,
    "--seed",
    str(args.seed),
    "--size",
    str(args.size),
    "--workers",
    "1",
  ]
  if args.no_progress:
    argv.append("--no-progress")
  quiet = contextlib.redirect_stdout(io.StringIO()) if _VERBOSITY < 0 else contextlib.nullcontext()
  with quiet:
    failed = build.main(argv)
  if failed != 0:
    return _err(f"building the demo object failed (see {root}/errors.json)")
  ex = load_eval_example(root, 0)
  t0 = time.perf_counter()
  recon, eps2d = fn(ex)
  t_rec = time.perf_counter() - t0
  _say(
    f"reconstructed {recon.num_gaussians} Gaussians in {t_rec:.2f} s "
    f"({'oracle' if args.oracle else 'model'})"
  )
  _print_parts(recon)
  export.export_all(
    out,
    recon,
    images=ex["images"],
    rbar=float(ex["rbar"]),
    gifs=not args.no_gifs,
    urdf_scale=args.metric_scale,
  )
  res = evaluate_reconstruction(recon, ex, EvalConfig(geometry=False), eps2d=eps2d)
  # Pos is defined for revolute GT joints only: the others print n/a (null in the JSON).
  ang = ", ".join(f"{a:.3g}" for a in res["ang_per_part"])
  pos = ", ".join("n/a" if p is None else f"{p:.4g}" for p in res["pos_per_part"])
  res["up_error_deg"] = _up_error_deg(recon, ex)
  print(
    f"joint errors vs ground truth: {res['n_pred']} parts found of {res['n_gt']}; "
    f"Ang per GT part [{ang}] deg, Pos [{pos}] (normalized units; n/a: prismatic)"
  )
  print(
    f"target-view PSNR {res['psnr']:.2f} dB (over the pixels an input view sees "
    f"{res['psnr_seen']:.2f} dB), SSIM {res['ssim']:.3f}"
  )
  print(
    f"input-camera rotation error {res['rot']:.1f} deg (mean over the "
    f"{len(res['rot_per_frame'])} cameras after camera 0; the guess 'all are camera 0': "
    f"{res['rot_identity']:.1f} deg)"
  )
  print(f"estimated up (the URDF's +z) is {res['up_error_deg']:.2f} deg from the true up")
  io_json.write(out / "demo_metrics.json", res)
  n, listing = _count_outputs(out, owned)
  print(f"wrote {n} files to {out}: {listing}")
  return 0


def _add_verbosity(p, default):
  # Accepted before and after the sub-command; sub-parsers use SUPPRESS so they do not reset
  # what the main parser read.
  p.add_argument(
    "-v",
    "--verbose",
    action="count",
    default=default,
    help="more output: also the libraries' INFO logs (orbax, absl)",
  )
  p.add_argument(
    "-q",
    "--quiet",
    action="count",
    default=default,
    help="less output: no progress bars or info lines, only warnings, errors and results",
  )


def _joint_targets(specs):
  out = {}
  for spec in specs or []:
    key, sep, val = spec.partition("=")
    try:
      out[int(key)] = float(val)
    except ValueError:
      raise ValueError(
        f"--joint {spec!r}: expected PART=VALUE, e.g. --joint 1=0.8 "
        "(theta in rad or d in normalized units)"
      ) from None
    if not sep:
      raise ValueError(f"--joint {spec!r}: expected PART=VALUE")
  return out


def cmd_render(args) -> int:
  from artsplat_jax.infer import rerender
  from artsplat_jax.infer.reconstruction_file import load_reconstruction

  rerender.check_out_suffix(args.out, animation=args.sweep or args.orbit, cli=True)
  recon, _ = load_reconstruction(args.reconstruction)
  state = _joint_targets(args.joint) if args.joint else args.state
  if args.joint:
    known = [p.index for p in recon.parts]
    unknown = sorted(set(state) - set(known))
    if unknown:
      return _err(
        f"--joint: no part {', '.join(map(str, unknown))} in {args.reconstruction} "
        f"(its moving parts: {', '.join(map(str, known)) or 'none, it is static'}; joints.json)"
      )
  view = dict(
    camera=args.camera, azimuth=args.azimuth, elevation=args.elevation, distance=args.distance
  )
  if not args.scale > 0:
    return _err(f"--scale must be positive, got {args.scale}")
  if args.sweep:
    if args.joint:
      return _err("--sweep moves every part through its states; it takes no --joint")
    path = rerender.save_frames(
      args.out, rerender.sweep_frames(recon, args.frames, args.scale, **view), args.fps
    )
  elif args.orbit:
    if args.camera is not None or args.azimuth is not None:
      return _err("--orbit goes all around: give --elevation/--distance, not --camera or --azimuth")
    path = rerender.save_frames(
      args.out,
      rerender.orbit_frames(recon, state, args.frames, args.elevation, args.distance, args.scale),
      args.fps,
    )
  else:
    path = rerender.save_image(args.out, rerender.render_view(recon, state, args.scale, **view))
  print(f"wrote {path}")
  return 0


def build_parser() -> argparse.ArgumentParser:
  from artsplat_jax import __version__
  from artsplat_jax.data.procedural import CATEGORIES

  p = argparse.ArgumentParser(
    prog="artsplat",
    description=__doc__.split("\n\n")[0],
    formatter_class=argparse.RawDescriptionHelpFormatter,
    epilog=__doc__.split("\n\n", 1)[1],
  )
  p.add_argument("--version", action="version", version=f"artsplat {__version__}")
  _add_verbosity(p, 0)
  sub = p.add_subparsers(dest="command", metavar="COMMAND")

  def common(sp):
    sp.add_argument(
      "--voxel-size",
      type=float,
      default=0.003,
      help="merge voxel in normalized units (<= 0: no merge; default 0.003)",
    )
    sp.add_argument(
      "--post",
      action="append",
      default=[],
      metavar="KEY=VALUE",
      help="a post-processing knob (repeatable; after --voxel-size): voxel_size, min_opacity, "
      "conf_quantile or parts.<PartConfig field>, e.g. --post parts.min_part_size=10 "
      "(artsplat_jax/infer/post_options.py; an unknown key lists the known ones)",
    )
    sp.add_argument("--no-progress", action="store_true", help="no progress bars")
    _add_verbosity(sp, argparse.SUPPRESS)

  def overwrite(sp):
    sp.add_argument(
      "--overwrite",
      action="store_true",
      help="--out may be non-empty: this command's earlier outputs there are "
      "removed first (other files stay)",
    )

  r = sub.add_parser(
    "reconstruct",
    help="images of >= 2 states -> articulated Gaussians + exports",
    description="Reconstruct an articulated object from images of >= 2 "
    "states (any size; resized/cropped as VGGT does). Writes per-state PLYs, "
    "joints.json, cameras.json, a URDF with meshes, GIF/MP4 sweeps and orbits "
    "and axis PNGs.",
  )
  r.add_argument("input", nargs="?", help="folder with one sub-folder of images per state")
  r.add_argument("--images", nargs="+", help="image files (instead of a folder)")
  r.add_argument("--states", nargs="+", help="a state label per --images file")
  r.add_argument("--out", required=True, help="output folder")
  r.add_argument("--checkpoint", default=None, help="checkpoint folder (default: bundled tiny)")
  r.add_argument(
    "--size",
    type=int,
    default=None,
    help="input width, a multiple of 14 (default: 448, or the model's img_size if smaller)",
  )
  r.add_argument("--no-gifs", action="store_true", help="skip the sweep/orbit GIFs and MP4s")
  overwrite(r)
  r.add_argument(
    "--metric-scale",
    type=float,
    default=1.0,
    metavar="M",
    help="URDF lengths = normalized units x M (e.g. metres per normalized "
    "unit, for a metric twin; default 1)",
  )
  r.add_argument(
    "--keep-background",
    action="store_true",
    help="make Gaussians of every pixel (default: the plain backdrop connected "
    "to the image border is left out, see docs/formats.md)",
  )
  common(r)
  r.set_defaults(fn=cmd_reconstruct)

  e = sub.add_parser(
    "evaluate",
    help="the paper's metrics on a dataset split",
    description="Evaluate on the eval-layout split of a dataset built with "
    "`artsplat data` (model or oracle); writes results.json / results.md.",
  )
  e.add_argument("--data", required=True, help="dataset root")
  e.add_argument("--split", default="test")
  g = e.add_mutually_exclusive_group()
  g.add_argument("--oracle", action="store_true", help="GT depth/cameras/joint maps")
  g.add_argument("--checkpoint", default=None, help="checkpoint folder (default: bundled tiny)")
  e.add_argument("--limit", type=int, default=0, help="first N objects only")
  e.add_argument(
    "--meshing",
    choices=("tsdf", "density"),
    default="tsdf",
    help="how surfaces for Chamfer distances come from the Gaussians",
  )
  e.add_argument("--no-geometry", action="store_true", help="skip Chamfer distances")
  e.add_argument("--out", required=True, help="report folder")
  common(e)
  e.set_defaults(fn=cmd_evaluate)

  d = sub.add_parser(
    "demo",
    help="procedural object -> reconstruction -> exports + errors",
    description="Generate a procedural object, render 2 x 4 input views, "
    "reconstruct with the bundled tiny checkpoint (or --oracle), write the "
    "outputs and print the joint errors.",
  )
  d.add_argument("--out", default="artsplat_demo", help="output folder")
  d.add_argument(
    "--category",
    default="cabinet",
    choices=CATEGORIES,
    metavar="CATEGORY",
    help=f"procedural category: {', '.join(CATEGORIES)} (default cabinet)",
  )
  d.add_argument("--seed", type=int, default=0)
  d.add_argument("--size", type=int, default=112, help="image size (multiple of 14)")
  d.add_argument("--oracle", action="store_true", help="use GT instead of the model")
  d.add_argument("--checkpoint", default=None, help="checkpoint folder (default: bundled tiny)")
  d.add_argument("--no-gifs", action="store_true", help="skip the sweep/orbit GIFs and MP4s")
  overwrite(d)
  d.add_argument(
    "--metric-scale",
    type=float,
    default=1.0,
    metavar="M",
    help="URDF lengths = normalized units x M (default 1)",
  )
  common(d)
  d.set_defaults(fn=cmd_demo)

  rr = sub.add_parser(
    "render",
    help="re-render a saved reconstruction at any state/view",
    description="Re-articulate and re-render the reconstruction.npz that "
    "`reconstruct`/`demo` wrote, without the model: one image, an "
    "articulation sweep or an orbit (.png; .gif or .mp4).",
  )
  rr.add_argument(
    "reconstruction", help="an output folder of reconstruct/demo, or its reconstruction.npz"
  )
  rr.add_argument(
    "--state",
    type=float,
    default=0.0,
    help="articulation t: 0 = state A, 1 = state B, in between interpolates, "
    "outside extrapolates (default 0)",
  )
  rr.add_argument(
    "--joint",
    action="append",
    metavar="PART=VALUE",
    help="absolute joint value of a part (theta rad / d normalized units; "
    "repeatable; other parts stay at state A), instead of --state",
  )
  rr.add_argument(
    "--camera", type=int, default=None, help="render from input camera K (cameras.json order)"
  )
  rr.add_argument(
    "--scale",
    type=float,
    default=1.0,
    help="image size as a multiple of the reconstruction's (e.g. 4 for a 224 px render of a "
    "56 px model's reconstruction; default 1)",
  )
  rr.add_argument(
    "--azimuth",
    type=float,
    default=None,
    help="degrees about the estimated up, 0 = camera 0's side (default 0)",
  )
  rr.add_argument(
    "--elevation",
    type=float,
    default=None,
    help="degrees above the horizontal (default: camera 0's)",
  )
  rr.add_argument(
    "--distance",
    type=float,
    default=None,
    help="from the object's centre, normalized units (default: camera 0's)",
  )
  mode = rr.add_mutually_exclusive_group()
  mode.add_argument("--sweep", action="store_true", help="animate the articulation")
  mode.add_argument("--orbit", action="store_true", help="animate a turn around the object")
  rr.add_argument("--frames", type=int, default=24, help="frames of a sweep/orbit")
  rr.add_argument("--fps", type=int, default=10)
  rr.add_argument("--out", required=True, help="image (.png) or animation (.gif/.mp4) file")
  _add_verbosity(rr, argparse.SUPPRESS)
  rr.set_defaults(fn=cmd_render)

  sub.add_parser("data", help="build datasets (artsplat data --help)", add_help=False)
  sub.add_parser(
    "convert-weights",
    help="VGGT/AnySplat weights -> checkpoint (artsplat convert-weights --help)",
    add_help=False,
  )
  return p


def _set_verbosity(level: int) -> None:
  """-q / -v: our console lines (`_say`), and absl's log level (orbax logs every checkpoint
  read at INFO through absl)."""
  global _VERBOSITY
  _VERBOSITY = max(-1, min(1, level))
  from absl import logging as absl_logging

  absl_logging.set_verbosity(absl_logging.INFO if _VERBOSITY > 0 else absl_logging.WARNING)


def main(argv=None) -> int:
  argv = list(sys.argv[1:] if argv is None else argv)
  # -v / -q before a delegated command; those parse their own arguments (and --help).
  level = 0
  while argv and argv[0] in ("-v", "--verbose", "-q", "--quiet"):
    level += 1 if argv.pop(0) in ("-v", "--verbose") else -1
  if argv and argv[0] in ("data", "convert-weights"):
    _set_verbosity(level)
    if argv[0] == "data":
      from artsplat_jax.data import build

      rest = argv[1:] + (["--no-progress"] if level < 0 and "--no-progress" not in argv else [])
      return int(build.main(rest) or 0)
    from artsplat_jax.model import weights

    return int(weights.main(argv[1:]) or 0)
  parser = build_parser()
  args = parser.parse_args(argv)
  _set_verbosity(level + args.verbose - args.quiet)
  if _VERBOSITY < 0 and hasattr(args, "no_progress"):
    args.no_progress = True
  if not getattr(args, "fn", None):
    parser.print_help()
    return 1
  with warnings.catch_warnings():
    warnings.showwarning = _show_warning  # one clean line instead of file:line: UserWarning
    try:
      return int(args.fn(args) or 0)
    except (ValueError, FileNotFoundError) as e:
      return _err(str(e))


if __name__ == "__main__":
  sys.exit(main())
