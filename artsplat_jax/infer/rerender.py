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


def save_image(path, image) -> Path:
  from PIL import Image

  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  Image.fromarray(np.asarray(image, np.uint8)).save(path)
  return path


def save_frames(path, frames, fps: int = 10) -> Path:
  """Frames as an animated GIF (.gif, looping, 1/fps s per frame) or an MP4 (.mp4, needs the
  imageio-ffmpeg package)."""
  import imageio.v2 as imageio

  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  suffix = path.suffix.lower()
  if suffix == ".gif":
    # imageio's pillow plugin reads `duration` in milliseconds per frame.
    imageio.mimsave(str(path), frames, duration=1000.0 / fps, loop=0)
  elif suffix == ".mp4":
    try:
      import imageio_ffmpeg  # noqa: F401
    except ImportError:
      raise ValueError(
        f"{path}: writing MP4 needs the imageio-ffmpeg package "
        "(pip install imageio-ffmpeg), or write a .gif"
      ) from None
    # libx264 wants even sizes: pad by repeating the last row/column.
    h, w = frames[0].shape[:2]
    frames = [np.pad(f, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge") for f in frames]
    imageio.mimsave(str(path), frames, fps=fps, macro_block_size=1)
  else:
    raise ValueError(f"{path}: animations are written as .gif or .mp4")
  return path
