"""Animations of a Reconstruction: articulation sweeps and orbits as GIF / MP4."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from artsplat_jax.infer.articulate_recon import part_targets
from artsplat_jax.infer.export.motion import joint_limits, unobserved_motion
from artsplat_jax.infer.reconstruction import Reconstruction

__all__ = [
  "to_uint8",
  "orbit_cameras",
  "write_animation",
  "sweep_targets",
  "write_sweep",
  "write_orbit",
  "write_sweep_gif",
  "write_orbit_gif",
]


def to_uint8(img):
  return (np.clip(np.asarray(img), 0, 1) * 255 + 0.5).astype(np.uint8)


def orbit_cameras(recon: Reconstruction, n: int = 24, elevation_deg: float = 20.0):
  """n cameras on a circle around the reconstruction's centre about the estimated up
  (`frame.estimate_up`), looking at it, at the distance of input camera 0, starting on its
  side, reusing its intrinsics. Returns (extrinsics [n,3,4], K [n,3,3])."""
  from artsplat_jax.infer.frame import view_camera

  az = np.linspace(0.0, 360.0, n, endpoint=False)
  return view_camera(recon, az, np.full(n, float(elevation_deg)))


def write_animation(path, frames, fps: int = 10) -> Path:
  """Write uint8 frames [H, W, 3] as an animation chosen by `path`'s suffix: `.gif` (looping,
  1/fps s per frame) or `.mp4` (H.264, yuv420p, via the ffmpeg binary of imageio-ffmpeg)."""
  import imageio.v2 as imageio

  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  frames = [np.asarray(f, np.uint8) for f in frames]
  if path.suffix.lower() == ".gif":
    # imageio's pillow GIF writer reads `duration` in milliseconds per frame.
    imageio.mimsave(str(path), frames, duration=1000.0 / fps, loop=0)
  elif path.suffix.lower() == ".mp4":
    try:
      import imageio_ffmpeg  # noqa: F401
    except ImportError:
      raise ValueError(
        f"{path}: writing MP4 needs the imageio-ffmpeg package "
        "(pip install imageio-ffmpeg), or write a .gif"
      ) from None
    h, w = frames[0].shape[:2]
    if h % 2 or w % 2:  # yuv420p needs even sizes: pad with the edge pixels
      frames = [np.pad(f, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge") for f in frames]
    import warnings

    with warnings.catch_warnings():
      # JAX warns on any fork; imageio-ffmpeg's subprocess execs ffmpeg right after it.
      warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
      imageio.mimsave(
        str(path),
        frames,
        fps=fps,
        codec="libx264",
        pixelformat="yuv420p",
        macro_block_size=1,
        quality=8,
      )
  else:
    raise ValueError(f"write_animation: {path}: suffix must be .gif or .mp4")
  return path


def sweep_targets(recon: Reconstruction, ts) -> list:
  """Per-part absolute targets [P] for each sweep parameter t.

  Parts that moved between the input states interpolate/extrapolate their observed values
  (t = 0 state 0, t = 1 state 1, as `articulate_to`); parts without observed motion
  (`unobserved_motion`) move over their estimated range instead, the URDF limits
  lo + clip(t, 0, 1) (hi - lo), so the sweep shows every part.
  """
  still = set(unobserved_motion(recon))
  out = []
  for t in ts:
    tgt = part_targets(recon, float(t))
    for i, p in enumerate(recon.parts):
      if p.index in still:
        lo, hi = joint_limits(p)
        tgt[i] = lo + float(np.clip(t, 0.0, 1.0)) * (hi - lo)
    out.append(tgt)
  return out


def write_sweep(
  stem, recon: Reconstruction, ts=None, view=(0, 0), fps: int = 10, formats=("gif", "mp4")
) -> list:
  """An articulation sweep t in `ts` (default -0.25..1.25, ping-pong) seen from input camera
  `view` = (state, view), written as `stem`.gif / .mp4 (`formats`). Parts without observed
  motion sweep over their estimated range (`sweep_targets`). Returns the paths."""
  from artsplat_jax.infer.rendering import render_state

  ts = np.linspace(-0.25, 1.25, 16) if ts is None else ts
  s, v = view
  frames = [
    to_uint8(
      render_state(recon, tgt, recon.extrinsics[s, v][None], recon.intrinsics[s, v][None])["color"][
        0
      ]
    )
    for tgt in sweep_targets(recon, ts)
  ]
  frames += frames[-2:0:-1]  # ping-pong without repeating the end frames
  stem = Path(stem)
  return [write_animation(stem.with_suffix(f".{f}"), frames, fps) for f in formats]


def write_orbit(
  stem, recon: Reconstruction, target=0.0, n: int = 24, fps: int = 10, formats=("gif", "mp4")
) -> list:
  """An orbit around the object at articulation `target`, as `stem`.gif / .mp4."""
  from artsplat_jax.infer.rendering import render_state

  exts, Ks = orbit_cameras(recon, n)
  colors = render_state(recon, target, exts, Ks)["color"]
  frames = [to_uint8(c) for c in colors]
  stem = Path(stem)
  return [write_animation(stem.with_suffix(f".{f}"), frames, fps) for f in formats]


def write_sweep_gif(path, recon: Reconstruction, ts=None, view=(0, 0), fps: int = 10) -> Path:
  """GIF of an articulation sweep (`write_sweep` with formats=("gif",))."""
  return write_sweep(Path(path).with_suffix(""), recon, ts, view, fps, ("gif",))[0]


def write_orbit_gif(path, recon: Reconstruction, target=0.0, n: int = 24, fps: int = 10) -> Path:
  """GIF of an orbit around the object at articulation `target`."""
  return write_orbit(Path(path).with_suffix(""), recon, target, n, fps, ("gif",))[0]
