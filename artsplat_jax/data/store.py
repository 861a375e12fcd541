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
- rgb: PNG (uint8 [H, W, 3]);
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
import zlib
from pathlib import Path

import numpy as np
from PIL import Image

VERSION = 1
_Q = 65534


def encode_frame(rgb, depth, part) -> tuple[list[bytes], tuple[float, float]]:
  """rgb [H, W, 3] float in [0, 1] or uint8, depth [H, W] (0 = bg), part [H, W] int ->
  ([png, depth blob, part blob], (zmin, zmax))."""
  rgb = np.asarray(rgb)
  if rgb.dtype != np.uint8:
    rgb = np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8)
  buf = io.BytesIO()
  Image.fromarray(rgb).save(buf, format="PNG", compress_level=1)
  depth = np.asarray(depth, np.float64)
  fg = depth > 0
  if fg.any():
    zmin, zmax = float(depth[fg].min()), float(depth[fg].max())
  else:
    zmin, zmax = 0.0, 0.0
  span = max(zmax - zmin, 1e-12)
  q = np.where(fg, np.round((depth - zmin) / span * _Q) + 1, 0).astype(np.uint16)
  part = np.asarray(part)
  if part.min(initial=0) < -1 or part.max(initial=0) > 127:
    raise ValueError(f"encode_frame: part labels must be in [-1, 127], got [{part.min()}, {part.max()}]")
  return [buf.getvalue(), zlib.compress(q.tobytes(), 3), zlib.compress(part.astype(np.int8).tobytes(), 3)], (zmin, zmax)


def decode_frame(blobs, zrange, H, W) -> dict:
  """Inverse of encode_frame -> dict(rgb uint8 [H, W, 3], depth float32 [H, W], part int32 [H, W])."""
  rgb = np.asarray(Image.open(io.BytesIO(blobs[0])).convert("RGB"))
  q = np.frombuffer(zlib.decompress(blobs[1]), np.uint16).reshape(H, W)
  zmin, zmax = float(zrange[0]), float(zrange[1])
  depth = np.where(q > 0, zmin + (q.astype(np.float64) - 1) / _Q * (zmax - zmin), 0.0).astype(np.float32)
  part = np.frombuffer(zlib.decompress(blobs[2]), np.int8).reshape(H, W).astype(np.int32)
  return dict(rgb=rgb, depth=depth, part=part)


class ObjectWriter:
  """Writes one object record; call `add(s, v, rgb, depth, part)` for every frame, then `close()`."""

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
    blobs, zr = encode_frame(rgb, depth, part)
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
      raise ValueError(f"ObjectWriter {self.final.name}: frames never written, e.g. (s, v) = {missing}")
    np.save(self.tmp / "index.npy", self.index)
    np.savez(self.tmp / "cameras.npz", extrinsics=self.extrinsics, intrinsics=self.intrinsics,
             depth_range=self.zrange)
    (self.tmp / "meta.json").write_text(json.dumps(self.meta, indent=1))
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
      raise IndexError(f"{self.name}: frame (s={s}, v={v}) outside {self.num_states}x{self.num_views}")
    ix = self.index[s, v]
    lo, hi = int(ix[0]), int(ix[4] + ix[5])
    raw = self._pread(lo, hi - lo)
    blobs = [raw[int(ix[2 * k]) - lo: int(ix[2 * k]) - lo + int(ix[2 * k + 1])] for k in range(3)]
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
    return (np.asarray(j["types"], np.int32).reshape(J), np.asarray(j["axes"], np.float64).reshape(J, 3),
            np.asarray(j["pivots"], np.float64).reshape(J, 3),
            np.asarray(self.meta["values"], np.float64).reshape(-1, J),
            np.asarray(self.meta["states"], np.float64).reshape(-1, J))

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
  tmp.write_text(json.dumps(manifest, indent=1))
  os.replace(tmp, p)
