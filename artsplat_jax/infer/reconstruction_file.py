"""`reconstruction.npz`: a Reconstruction saved whole, to re-articulate and re-render it later
without the model (`artsplat render`). Plain arrays only (loads with allow_pickle=False).

Keys (canonical frame = predicted camera 0, normalized units; M Gaussians, P parts, S states,
V views):
  format            "artsplat-reconstruction/1"
  means [M,3] quats [M,4] wxyz scales [M,3] opacities [M] sh [M,K,3] state [M] int32
  part [M] int32    part label (0 = static base, k = part k)
  part_index [P] int32, part_type [P] int32 (1 revolute, 2 prismatic), part_axis [P,3],
  part_pivot [P,3], part_values [P,S] (NaN = not seen), part_support [P] int64,
  part_confidence [P], part_warning [P] str ("" = none), part_diagnostics (JSON string)
  extrinsics [S,V,3,4] w2c, intrinsics [S,V,3,3] (pixel-centre convention), image_size [2]
    = (height, width)
  message str ("" = none), rbar float (NaN = unknown: object units per normalized unit)
  up [3], up_source str, canonical_from_gravity [4,4]: the gravity-aligned frame of the URDF
    (`infer.frame.gravity_frame`)
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from artsplat_jax.infer.parts import Part
from artsplat_jax.infer.reconstruction import Reconstruction

__all__ = ["FORMAT", "FILENAME", "save_reconstruction", "load_reconstruction"]

FORMAT = "artsplat-reconstruction/1"
FILENAME = "reconstruction.npz"


def _plain(v):
  if isinstance(v, (np.floating, np.integer)):
    return v.item()
  if isinstance(v, float) and not np.isfinite(v):
    return None
  return v


def save_reconstruction(path, recon: Reconstruction, rbar: float | None = None) -> Path:
  """Write `recon` to path (a .npz file, or a folder: <folder>/reconstruction.npz)."""
  from artsplat_jax.infer.frame import gravity_frame

  path = Path(path)
  if path.suffix != ".npz":
    path = path / FILENAME
  path.parent.mkdir(parents=True, exist_ok=True)
  P, S = len(recon.parts), recon.num_states
  g = gravity_frame(recon)
  diag = [{k: _plain(v) for k, v in p.diagnostics.items()} for p in recon.parts]
  arrays = dict(
    format=np.array(FORMAT),
    means=recon.means.astype(np.float32),
    quats=recon.quats.astype(np.float32),
    scales=recon.scales.astype(np.float32),
    opacities=recon.opacities.astype(np.float32),
    sh=recon.sh.astype(np.float32),
    state=recon.state.astype(np.int32),
    part=recon.part.astype(np.int32),
    part_index=np.array([p.index for p in recon.parts], np.int32),
    part_type=np.array([p.joint_type for p in recon.parts], np.int32),
    part_axis=np.array([p.axis for p in recon.parts], np.float64).reshape(P, 3),
    part_pivot=np.array([p.pivot for p in recon.parts], np.float64).reshape(P, 3),
    part_values=np.array([p.values for p in recon.parts], np.float64).reshape(P, S),
    part_support=np.array([p.support for p in recon.parts], np.int64),
    part_confidence=np.array([p.confidence for p in recon.parts], np.float64),
    part_warning=np.array([p.warning or "" for p in recon.parts], dtype=np.str_).reshape(P),
    part_diagnostics=np.array(json.dumps(diag)),
    extrinsics=recon.extrinsics.astype(np.float32),
    intrinsics=recon.intrinsics.astype(np.float32),
    image_size=np.array([recon.height, recon.width], np.int64),
    message=np.array(recon.message or ""),
    rbar=np.array(np.nan if rbar is None else float(rbar)),
    up=g["up"],
    up_source=np.array(g["up_source"]),
    canonical_from_gravity=g["canonical_from_gravity"],
  )
  np.savez_compressed(path, **arrays)
  return path


def load_reconstruction(path) -> tuple[Reconstruction, dict]:
  """Read a reconstruction.npz (or the folder holding one).

  Returns (Reconstruction, info) with info = dict(rbar (float | None), up [3], up_source,
  canonical_from_gravity [4, 4], path). Raises FileNotFoundError / ValueError with the file's
  name when it is missing or not a reconstruction file.
  """
  path = Path(path)
  if path.is_dir():
    path = path / FILENAME
  if not path.is_file():
    raise FileNotFoundError(
      f"{path}: no saved reconstruction (`artsplat reconstruct` and "
      f"`artsplat demo` write {FILENAME} into their --out folder)"
    )
  hint = (
    f"give the --out folder of `artsplat reconstruct` / `artsplat demo`, or the {FILENAME} in it"
  )
  if path.suffix.lower() != ".npz":
    raise ValueError(f"{path}: not a {FILENAME} ({hint})")
  try:
    z = np.load(path, allow_pickle=False)
    fmt = str(z["format"]) if "format" in z.files else None
  except Exception as e:  # a truncated or foreign file
    raise ValueError(
      f"{path}: not a readable {FILENAME} ({type(e).__name__}: {str(e).split('.')[0]}; {hint})"
    ) from None
  if fmt != FORMAT:
    raise ValueError(f"{path}: format {fmt!r}, expected {FORMAT!r}")
  diag = json.loads(str(z["part_diagnostics"]))
  parts = []
  for i in range(z["part_index"].shape[0]):
    w = str(z["part_warning"][i])
    parts.append(
      Part(
        index=int(z["part_index"][i]),
        joint_type=int(z["part_type"][i]),
        axis=z["part_axis"][i].astype(np.float64),
        pivot=z["part_pivot"][i].astype(np.float64),
        values=z["part_values"][i].astype(np.float64),
        support=int(z["part_support"][i]),
        confidence=float(z["part_confidence"][i]),
        diagnostics=diag[i],
        warning=w or None,
      )
    )
  h, w_ = (int(x) for x in z["image_size"])
  recon = Reconstruction(
    means=z["means"],
    quats=z["quats"],
    scales=z["scales"],
    opacities=z["opacities"],
    sh=z["sh"],
    state=z["state"],
    part=z["part"],
    parts=parts,
    extrinsics=z["extrinsics"],
    intrinsics=z["intrinsics"],
    height=h,
    width=w_,
    message=str(z["message"]) or None,
  )
  rbar = float(z["rbar"])
  info = dict(
    rbar=rbar if np.isfinite(rbar) else None,
    up=z["up"],
    up_source=str(z["up_source"]),
    canonical_from_gravity=z["canonical_from_gravity"],
    path=path,
  )
  return recon, info
