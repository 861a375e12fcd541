"""joints.json and cameras.json (docs/formats.md); strict JSON (`io_json`: null, never NaN).

Frames and units: the canonical frame of the first input camera (OpenCV axes: x right, y down,
z forward), lengths in normalized units (divided by r̄), angles in radians.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from artsplat_jax import io_json
from artsplat_jax.geometry.joints import joint_info
from artsplat_jax.infer.export.motion import motion_note
from artsplat_jax.infer.reconstruction import Reconstruction

__all__ = ["joints_dict", "write_joints_json", "cameras_dict", "write_cameras_json"]

_FRAME = (
  "canonical: OpenCV camera frame of input image 0 (state 0, view 0), x right, y down, "
  "z forward; lengths in normalized units (object units / rbar)"
)


def _floats(a):
  return [float(x) if np.isfinite(x) else None for x in np.asarray(a, np.float64).reshape(-1)]


def joints_dict(recon: Reconstruction, rbar: float | None = None) -> dict:
  """The joints.json content (see docs/formats.md). `message` joins the reconstruction's own
  message and `motion_note`."""
  parts = []
  for p in recon.parts:
    parts.append(
      dict(
        index=p.index,
        type=p.type_name,
        axis=_floats(p.axis),
        pivot=_floats(p.pivot) if joint_info(p.joint_type).has_pivot else None,
        values=_floats(p.values),
        value_unit=joint_info(p.joint_type).unit,
        num_gaussians=p.support,
        confidence=float(p.confidence),
        warning=p.warning,
        diagnostics={
          k: (float(v) if isinstance(v, (int, float, np.floating)) else v)
          for k, v in p.diagnostics.items()
        },
      )
    )
  return dict(
    format="artsplat-joints/1",
    frame=_FRAME,
    num_states=recon.num_states,
    rbar=None if rbar is None else float(rbar),
    static=not recon.parts,
    message=" ".join(m for m in (recon.message, motion_note(recon)) if m) or None,
    parts=parts,
  )


def write_joints_json(path, recon: Reconstruction, rbar: float | None = None) -> Path:
  return io_json.write(path, joints_dict(recon, rbar), indent=2)


def cameras_dict(recon: Reconstruction, files=None) -> dict:
  """The cameras.json content: per input image world-to-camera 4x4 and intrinsics (pixels)."""
  s_, v_ = recon.extrinsics.shape[:2]
  cams = []
  for s in range(s_):
    for v in range(v_):
      w2c = np.eye(4)
      w2c[:3] = recon.extrinsics[s, v]
      cams.append(
        dict(
          state=s,
          view=v,
          file=None if files is None else str(files[s][v]),
          world_to_camera=w2c.tolist(),
          intrinsics=np.asarray(recon.intrinsics[s, v], float).tolist(),
          width=recon.width,
          height=recon.height,
        )
      )
  return dict(
    format="artsplat-cameras/1",
    frame=_FRAME,
    pixel_convention="pixel (row i, col j) has its centre at (j + 0.5, i + 0.5)",
    image_size=[recon.height, recon.width],
    cameras=cams,
  )


def write_cameras_json(path, recon: Reconstruction, files=None) -> Path:
  return io_json.write(path, cameras_dict(recon, files), indent=2)
