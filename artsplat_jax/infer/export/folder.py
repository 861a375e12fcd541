"""`export_all`: every export of a Reconstruction into one output folder (`EXPORT_OUTPUTS`)."""

from __future__ import annotations

import os
from pathlib import Path

from artsplat_jax.infer.articulate_recon import articulate_to
from artsplat_jax.infer.export.animation import write_orbit, write_sweep
from artsplat_jax.infer.export.axes import write_axis_overlays
from artsplat_jax.infer.export.json_files import write_cameras_json, write_joints_json
from artsplat_jax.infer.export.ply import write_ply
from artsplat_jax.infer.export.urdf import write_urdf
from artsplat_jax.infer.reconstruction import Reconstruction
from artsplat_jax.infer.reconstruction_file import save_reconstruction

__all__ = ["EXPORT_OUTPUTS", "export_all"]

# What `export_all` writes into its folder (glob patterns; folders count as a whole). The CLI's
# --overwrite removes exactly these before writing, and counts them after.
EXPORT_OUTPUTS = (
  "gaussians_state*.ply",
  "joints.json",
  "cameras.json",
  "urdf",
  "sweep.gif",
  "sweep.mp4",
  "orbit.gif",
  "orbit.mp4",
  "axes",
  "reconstruction.npz",
)


def export_all(
  out_dir,
  recon: Reconstruction,
  images=None,
  files=None,
  rbar=None,
  gifs: bool = True,
  urdf_scale: float = 1.0,
) -> dict:
  """Everything into out_dir: gaussians_state{s}.ply per input state (with part labels),
  reconstruction.npz, joints.json, cameras.json, URDF + meshes, sweep/orbit GIFs and MP4s
  (`gifs`) and axis PNGs (if images given). urdf_scale: URDF length units per normalized
  unit. See EXPORT_OUTPUTS for the names."""
  out_dir = Path(out_dir)
  out_dir.mkdir(parents=True, exist_ok=True)
  written = {}
  for s in range(recon.num_states):
    written[f"ply_state{s}"] = write_ply(
      out_dir / f"gaussians_state{s}.ply", articulate_to(recon, float(s)).replace(part=recon.part)
    )
  written["reconstruction"] = save_reconstruction(out_dir / "reconstruction.npz", recon, rbar)
  written["joints"] = write_joints_json(out_dir / "joints.json", recon, rbar)
  written["cameras"] = write_cameras_json(out_dir / "cameras.json", recon, files)
  written["urdf"] = write_urdf(out_dir / "urdf", recon, scale=urdf_scale)
  if gifs:
    written["sweep"] = write_sweep(out_dir / "sweep", recon)
    written["orbit"] = write_orbit(out_dir / "orbit", recon)
  if images is not None:
    written["axes"] = write_axis_overlays(out_dir / "axes", recon, images)
  return {
    k: (str(v) if isinstance(v, os.PathLike) else [str(x) for x in v]) for k, v in written.items()
  }
