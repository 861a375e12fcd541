"""Re-articulate and re-render a (saved) Reconstruction: one view, a sweep, an orbit.

Views are either an input camera (index k in cameras.json order: state-major, k = s * V + v) or
a camera at (azimuth, elevation) about the estimated up, looking at the object's centre
(`frame.view_camera`; azimuth 0 = camera 0's side, elevation default = camera 0's own).
Images are uint8 [H, W, 3] on a white background at the reconstruction's image size times
`scale` (a finer grid of the same cameras; the dilation follows, `rendering.grid_eps2d`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from artsplat_jax.infer import frame
from artsplat_jax.infer.reconstruction import Reconstruction

__all__ = [
  "choose_camera",
  "camera0_elevation",
  "render_view",
  "sweep_frames",
  "orbit_frames",
  "check_out_suffix",
  "save_image",
  "save_frames",
]


def _to_uint8(img):
  return (np.clip(np.asarray(img), 0, 1) * 255 + 0.5).astype(np.uint8)


def camera0_elevation(recon: Reconstruction) -> float:
  """Elevation (degrees) of input camera 0 above the object's centre, about the estimated up."""
  c = frame.object_center(recon)
  up = frame.estimate_up(recon.extrinsics, c)[0]
  c0 = -recon.extrinsics[0, 0, :, :3].T.astype(np.float64) @ recon.extrinsics[0, 0, :, 3]
  d = c0 - c
  return float(np.degrees(np.arcsin(np.clip(d @ up / max(np.linalg.norm(d), 1e-12), -1, 1))))


def choose_camera(
  recon: Reconstruction, camera: int | None = None, azimuth=None, elevation=None, distance=None
) -> tuple[np.ndarray, np.ndarray]:
  """(extrinsics [N, 3, 4], K [N, 3, 3]) of the requested view(s).

  camera: an input camera index (exclusive with azimuth/elevation). Otherwise azimuth
  (default 0) and elevation (default camera 0's) in degrees, scalars or [N].
  """
  s_, v_ = recon.extrinsics.shape[:2]
  if camera is not None:
    if azimuth is not None or elevation is not None:
      raise ValueError("give either --camera or --azimuth/--elevation, not both")
    if not 0 <= int(camera) < s_ * v_:
      raise ValueError(
        f"--camera {camera}: the reconstruction has input cameras "
        f"0..{s_ * v_ - 1} ({s_} states x {v_} views)"
      )
    s, v = divmod(int(camera), v_)
    return recon.extrinsics[s, v][None], recon.intrinsics[s, v][None]
  az = 0.0 if azimuth is None else azimuth
  el = camera0_elevation(recon) if elevation is None else elevation
  return frame.view_camera(recon, az, el, distance)


def _scaled(recon: Reconstruction, K, scale: float):
  """(K [N,3,3], height, width) of a render `scale` times the reconstruction's image size."""
  scale = float(scale)
  if not np.isfinite(scale) or scale <= 0:
    raise ValueError(f"scale must be a positive number, got {scale}")
  h, w = max(1, round(recon.height * scale)), max(1, round(recon.width * scale))
  K = np.array(K, np.float32, copy=True)
  # pixel coordinates (centres at +0.5) stretch with the grid: fx, fy, cx, cy by w/W and h/H
  K[..., 0, :] *= w / recon.width
  K[..., 1, :] *= h / recon.height
  return K, h, w


def _render(recon, state, ext, K, scale):
  from artsplat_jax.infer.rendering import render_state

  K, h, w = _scaled(recon, K, scale)
  return render_state(recon, state, ext, K, h, w)["color"]


def render_view(recon: Reconstruction, state=0.0, scale: float = 1.0, **view) -> np.ndarray:
  """uint8 [H·scale, W·scale, 3] of `recon` at articulation `state` (see `articulate_to`) from
  one view (`choose_camera` keywords)."""
  ext, K = choose_camera(recon, **view)
  return _to_uint8(_render(recon, state, ext[:1], K[:1], scale)[0])


def sweep_frames(recon: Reconstruction, n: int = 16, scale: float = 1.0, **view) -> list:
  """An articulation sweep t = 0 .. S-1 and back (ping-pong) from one view."""
  ext, K = choose_camera(recon, **view)
  ts = np.linspace(0.0, max(recon.num_states - 1, 1), max(int(n), 2))
  frames = [_to_uint8(_render(recon, float(t), ext[:1], K[:1], scale)[0]) for t in ts]
  return frames + frames[-2:0:-1]


def orbit_frames(
  recon: Reconstruction, state=0.0, n: int = 24, elevation=None, distance=None, scale=1.0
) -> list:
  """n views all around the object (azimuth 0..360) at articulation `state`."""
  el = camera0_elevation(recon) if elevation is None else elevation
  az = np.linspace(0.0, 360.0, max(int(n), 1), endpoint=False)
  ext, K = frame.view_camera(recon, az, np.full_like(az, el), distance)
  return [_to_uint8(c) for c in _render(recon, state, ext, K, scale)]


IMAGE_SUFFIXES = (".png",)
ANIMATION_SUFFIXES = (".gif", ".mp4")


def check_out_suffix(path, animation: bool, *, cli: bool = False) -> None:
  """ValueError naming the accepted suffixes unless `path` ends in one for this kind of output
  (an image: .png; an animation: .gif or .mp4); checked before any rendering. `cli`: word the
  message for `artsplat render` (its --out, --sweep and --orbit flags)."""
  ok = ANIMATION_SUFFIXES if animation else IMAGE_SUFFIXES
  suffix = Path(path).suffix.lower()
  if suffix not in ok:
    if not cli:
      kind = "an animation" if animation else "an image"
      raise ValueError(f"{path}: {kind} is written as {' or '.join(ok)}")
    kind = "an animation (--sweep/--orbit)" if animation else "an image"
    raise ValueError(
      f"--out {path}: {kind} is written as {' or '.join(ok)}"
      + ("" if animation else "; --sweep or --orbit write .gif or .mp4")
    )


def save_image(path, image) -> Path:
  """uint8 [H, W, 3] as a PNG (`IMAGE_SUFFIXES`)."""
  from PIL import Image

  check_out_suffix(path, animation=False)
  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  Image.fromarray(np.asarray(image, np.uint8)).save(path)
  return path


def save_frames(path, frames, fps: int = 10) -> Path:
  """Frames as an animated GIF (.gif, looping, 1/fps s per frame) or an MP4 (.mp4, needs the
  imageio-ffmpeg package): `export.write_animation`, the writer of the exported animations,
  which also refuses any other suffix (the CLI checks it before rendering, `check_out_suffix`)."""
  from artsplat_jax.infer.export.animation import write_animation

  return write_animation(path, frames, fps)
