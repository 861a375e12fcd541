"""On-disk dataset: per-object frame records with random access to single frames.

Layout of a dataset root:
```
root/manifest.json            {"version", "splits": {split: [object names]}, "objects": {...}}
root/errors.json              objects that failed to build, with the error (build goes on)
root/assets/<name>/           procedural object folders (PartNet-Mobility format)
root/objects/<name>/meta.json object record: layout, joints (normalized frame), states, ...
root/objects/<name>/cameras.npz  extrinsics [S, V, 3, 4], intrinsics [S, V, 3, 3], depth_range [S, V, 2]
root/objects/<name>/index.npy    [S, V, 6] int64: (offset, length) of rgb, depth, part blobs
root/objects/<name>/frames.bin   concatenated blobs
```
Frame encoding (compact, decodable one frame at a time with a single pread):
- rgb: PNG (uint8 [H, W, 3]; written by `png_rgb8`: filter type 0, zlib level 1);
- depth: uint16 zlib, 0 = background, else zmin + (q - 1) / 65534 (zmax - zmin) with the
  frame's (zmin, zmax) from depth_range: error <= (zmax - zmin) / 131068 (~1e-5 of the extent);
- part: int8 zlib (-1 background, 0 base, k part k).
An object folder appears under objects/ only when complete (written as <name>.partial, then
renamed), which is what resume relies on.

"World" below is the renderer's normalized object frame (see `render`).
"""

from __future__ import annotations

import io
import json
import os
import shutil
import struct
import zlib
from pathlib import Path

import numpy as np
from PIL import Image

from artsplat_jax import io_json

VERSION = 1
_Q = 65534


def _png_chunk(tag: bytes, data: bytes) -> bytes:
  return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))


def _png(raw, h: int, w: int) -> bytes:
  """PNG of filtered RGB8 rows raw [h, 1 + 3 w] (C-contiguous; first byte of a row = filter)."""
  return b"".join(
    [
      _PNG_SIG,
      _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)),
      _png_chunk(b"IDAT", zlib.compress(raw.data, 1)),
      _png_chunk(b"IEND", b""),
    ]
  )


def _raw_rows(rgb8) -> np.ndarray:
  """[..., H, W, 3] uint8 -> [..., H, 1 + 3 W]: PNG rows, each with filter type 0 (none)."""
  *lead, h, w, _ = rgb8.shape
  raw = np.zeros((*lead, h, 1 + 3 * w), np.uint8)
  raw[..., 1:] = rgb8.reshape(*lead, h, 3 * w)
  return raw


def png_rgb8(rgb8) -> bytes:
  """PNG bytes of an RGB uint8 image [H, W, 3]: 8-bit truecolour, every row with filter type 0
  (none), one IDAT at zlib level 1. Any PNG reader decodes it (the store reads with PIL). On
  the renderer's frames (white background, nearest-texel textures) it is about twice as fast
  as PIL's adaptive filters and ~15% smaller."""
  a = np.asarray(rgb8)
  if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
    raise ValueError(f"png_rgb8: expected [H, W, 3] uint8, got {a.shape} {a.dtype}")
  return _png(_raw_rows(a), a.shape[0], a.shape[1])


_PNG_SIG = b"\x89PNG\r\n\x1a\n"


def to_uint8(rgb) -> np.ndarray:
  """float [0, 1] -> uint8 (round half to even, clipped); uint8 passes through."""
  rgb = np.asarray(rgb)
  if rgb.dtype != np.uint8:
    rgb = np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8)
  return rgb


def quantize_depth(depth) -> tuple[np.ndarray, list[tuple[float, float]]]:
  """depth [..., H, W] (0 = background) -> (q uint16 [..., H, W], [(zmin, zmax)] per frame):
  q = 0 on background, else round((z - zmin) / (zmax - zmin) * 65534) + 1 (in float64) with
  the frame's own range ((0, 0) for a frame without foreground)."""
  depth = np.asarray(depth)
  H, W = depth.shape[-2:]
  n = H * W
  flat = depth.reshape(-1)
  V = len(flat) // n if n else 0
  fg = np.flatnonzero(flat > 0)
  z = flat.take(fg).astype(np.float64)
  vi = fg // n
  zmin, zmax = np.zeros(V), np.zeros(V)
  counts = np.bincount(vi, minlength=V)
  has = counts > 0
  if fg.size:  # per-frame min / max over the frame's run of foreground values
    st = (np.cumsum(counts) - counts)[has]
    zmin[has] = np.minimum.reduceat(z, st)
    zmax[has] = np.maximum.reduceat(z, st)
  span = np.maximum(zmax - zmin, 1e-12)
  q = np.zeros(V * n, np.uint16)
  q[fg] = np.round((z - zmin.take(vi)) / span.take(vi) * _Q) + 1
  return q.reshape(depth.shape), [(float(a), float(b)) for a, b in zip(zmin, zmax)]


def _check_part(part, fn):
  part = np.asarray(part)
  if part.min(initial=0) < -1 or part.max(initial=0) > 127:
    raise ValueError(f"{fn}: part labels must be in [-1, 127], got [{part.min()}, {part.max()}]")
  return part


def encode_frame(rgb, depth, part) -> tuple[list[bytes], tuple[float, float]]:
  """rgb [H, W, 3] float in [0, 1] or uint8, depth [H, W] (0 = bg), part [H, W] int ->
  ([png, depth blob, part blob], (zmin, zmax))."""
  part = _check_part(part, "encode_frame")
  q, zr = quantize_depth(depth)
  return [
    png_rgb8(to_uint8(rgb)),
    zlib.compress(q.tobytes(), 3),
    zlib.compress(part.astype(np.int8).tobytes(), 3),
  ], zr[0]


def encode_frames(rgb, depth, part) -> list[tuple[list[bytes], tuple[float, float]]]:
  """`encode_frame` of each of V frames (rgb [V, H, W, 3], depth [V, H, W], part [V, H, W]),
  the per-pixel work done once over the batch; the same bytes as frame-by-frame."""
  part = _check_part(part, "encode_frames").astype(np.int8)
  rgb8 = to_uint8(rgb)
  V, H, W = rgb8.shape[:3]
  raw = _raw_rows(rgb8)
  q, zr = quantize_depth(depth)
  return [
    (
      [_png(raw[v], H, W), zlib.compress(q[v].tobytes(), 3), zlib.compress(part[v].tobytes(), 3)],
      zr[v],
    )
    for v in range(V)
  ]


def decode_frame(blobs, zrange, H, W) -> dict:
  """Inverse of encode_frame -> dict(rgb uint8 [H, W, 3], depth float32 [H, W], part int32 [H, W])."""
  rgb = np.asarray(Image.open(io.BytesIO(blobs[0])).convert("RGB"))
  q = np.frombuffer(zlib.decompress(blobs[1]), np.uint16).reshape(H, W)
  zmin, zmax = float(zrange[0]), float(zrange[1])
  depth = np.where(q > 0, zmin + (q.astype(np.float64) - 1) / _Q * (zmax - zmin), 0.0).astype(
    np.float32
  )
  part = np.frombuffer(zlib.decompress(blobs[2]), np.int8).reshape(H, W).astype(np.int32)
  return dict(rgb=rgb, depth=depth, part=part)


class ObjectWriter:
  """Writes one object record; call `add(s, v, rgb, depth, part)` for every frame (or
  `add_views(s, ...)` for all views of a state), then `close()`."""

  def __init__(self, root, name: str, meta: dict, extrinsics, intrinsics):
    self.final = Path(root) / "objects" / name
    self.tmp = Path(root) / "objects" / f"{name}.partial"
    if self.tmp.exists():
      shutil.rmtree(self.tmp)
    self.tmp.mkdir(parents=True)
    self.meta = dict(meta, version=VERSION, name=name)
    self.extrinsics = np.asarray(extrinsics, np.float32)
    self.intrinsics = np.asarray(intrinsics, np.float32)
    S, V = self.extrinsics.shape[:2]
    self.index = np.full((S, V, 6), -1, np.int64)
    self.zrange = np.zeros((S, V, 2), np.float32)
    self.f = open(self.tmp / "frames.bin", "wb")
    self.off = 0

  def add(self, s: int, v: int, rgb, depth, part):
    self._write(s, v, *encode_frame(rgb, depth, part))

  def add_views(self, s: int, rgb, depth, part):
    """Frames (s, 0..V'-1) at once: rgb [V', H, W, 3], depth [V', H, W], part [V', H, W]."""
    for v, (blobs, zr) in enumerate(encode_frames(rgb, depth, part)):
      self._write(s, v, blobs, zr)

  def _write(self, s, v, blobs, zr):
    for k, b in enumerate(blobs):
      self.f.write(b)
      self.index[s, v, 2 * k] = self.off
      self.index[s, v, 2 * k + 1] = len(b)
      self.off += len(b)
    self.zrange[s, v] = zr

  def close(self):
    self.f.close()
    if (self.index < 0).any():
      missing = np.argwhere((self.index < 0).any(-1))[:5].tolist()
      raise ValueError(
        f"ObjectWriter {self.final.name}: frames never written, e.g. (s, v) = {missing}"
      )
    np.save(self.tmp / "index.npy", self.index)
    np.savez(
      self.tmp / "cameras.npz",
      extrinsics=self.extrinsics,
      intrinsics=self.intrinsics,
      depth_range=self.zrange,
    )
    (self.tmp / "meta.json").write_text(io_json.dumps(self.meta, indent=1))
    if self.final.exists():
      shutil.rmtree(self.final)
    os.replace(self.tmp, self.final)
    return self.final


def is_complete(root, name: str) -> bool:
  return (Path(root) / "objects" / name / "meta.json").is_file()


class ObjectRecord:
  """Read access to one stored object. Frames are read one at a time (one pread each).

  Pickles without its open file (safe to hand to grain worker processes).
  """

  def __init__(self, root, name: str):
    self.dir = Path(root) / "objects" / name
    if not (self.dir / "meta.json").is_file():
      raise FileNotFoundError(f"ObjectRecord: object {name!r} not found (or incomplete) in {root}")
    self.name = name
    self.meta = json.loads((self.dir / "meta.json").read_text())
    cams = np.load(self.dir / "cameras.npz")
    self.extrinsics = cams["extrinsics"]
    self.intrinsics = cams["intrinsics"]
    self.depth_range = cams["depth_range"]
    self.index = np.load(self.dir / "index.npy", mmap_mode="r")
    self.H, self.W = self.meta["height"], self.meta["width"]
    self._fd = None

  @property
  def num_states(self) -> int:
    return self.extrinsics.shape[0]

  @property
  def num_views(self) -> int:
    return self.extrinsics.shape[1]

  def _pread(self, off, n) -> bytes:
    if self._fd is None:
      self._fd = os.open(self.dir / "frames.bin", os.O_RDONLY)
    return os.pread(self._fd, int(n), int(off))

  def read_frame(self, s: int, v: int) -> dict:
    """dict(rgb uint8 [H, W, 3], depth float32 [H, W] world camera z, part int32 [H, W])."""
    if not (0 <= s < self.num_states and 0 <= v < self.num_views):
      raise IndexError(
        f"{self.name}: frame (s={s}, v={v}) outside {self.num_states}x{self.num_views}"
      )
    ix = self.index[s, v]
    lo, hi = int(ix[0]), int(ix[4] + ix[5])
    raw = self._pread(lo, hi - lo)
    blobs = [raw[int(ix[2 * k]) - lo : int(ix[2 * k]) - lo + int(ix[2 * k + 1])] for k in range(3)]
    return decode_frame(blobs, self.depth_range[s, v], self.H, self.W)

  def read_frames(self, states, views) -> dict:
    """Frames of states [S'] x views [S', V'] (views per state) -> dict of [S', V', ...] plus
    extrinsics [S', V', 3, 4] and intrinsics [S', V', 3, 3]."""
    states = np.asarray(states, np.int64)
    views = np.asarray(views, np.int64).reshape(len(states), -1)
    fr = [[self.read_frame(s, v) for v in vs] for s, vs in zip(states, views)]
    out = {k: np.stack([np.stack([f[k] for f in row]) for row in fr]) for k in fr[0][0]}
    out["extrinsics"] = self.extrinsics[states[:, None], views]
    out["intrinsics"] = self.intrinsics[states[:, None], views]
    return out

  def joints(self):
    """(types [J] int32, axes [J, 3], pivots [J, 3] world, values [S, J] world units, s [S, J])."""
    j = self.meta["joints"]
    J = len(j["types"])
    return (
      np.asarray(j["types"], np.int32).reshape(J),
      np.asarray(j["axes"], np.float64).reshape(J, 3),
      np.asarray(j["pivots"], np.float64).reshape(J, 3),
      np.asarray(self.meta["values"], np.float64).reshape(-1, J),
      np.asarray(self.meta["states"], np.float64).reshape(-1, J),
    )

  def object_dir(self, root=None) -> Path:
    """The object's source folder (URDF + meshes, for GT meshes); relative paths are under root."""
    p = Path(self.meta["object_dir"])
    return p if p.is_absolute() else (self.dir.parent.parent / p)

  def __getstate__(self):
    d = dict(self.__dict__)
    d["_fd"] = None
    d["index"] = np.asarray(self.index)
    return d

  def close(self):
    """Close the frames file (reopened on the next read)."""
    if getattr(self, "_fd", None) is not None:
      fd, self._fd = self._fd, None
      os.close(fd)

  def __del__(self, _close=os.close):
    # bound default: at interpreter exit the os module may already be torn down
    fd = getattr(self, "_fd", None)
    if fd is not None:
      try:
        _close(fd)
      except OSError:
        pass


def read_manifest(root) -> dict:
  p = Path(root) / "manifest.json"
  if not p.is_file():
    raise FileNotFoundError(f"read_manifest: no manifest.json in {root} (run the builder first)")
  return json.loads(p.read_text())


def write_manifest(root, manifest: dict):
  p = Path(root) / "manifest.json"
  tmp = p.with_suffix(".json.tmp")
  tmp.write_text(io_json.dumps(manifest, indent=1))
  os.replace(tmp, p)
