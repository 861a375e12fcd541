"""Ground-truth renderer: RGB, depth and part labels by ray casting (embreex, single hit).

Frames: a `RenderScene` lives in the *normalized* object frame: the object frame translated so
the closed-state (s = 0) bounding-box centre is the origin and scaled so that box's largest side
is `EXTENT` (= 1). Cameras (OpenCV w2c [3, 4], K [3, 3] pixels) are given in that frame; rays go
through pixel centres (j + 0.5, i + 0.5), the rasterizer's convention.

Shading: texture (nearest texel, wrapped uv) or material colour, times ambient + Lambert from two
fixed world lights (view-independent, so the same surface point looks the same from every view),
on a white background.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from artsplat_jax.data.assets import ArticulatedObject
from artsplat_jax.data.cameras import pixel_rays

EXTENT = 1.0
_LIGHTS = np.array([[0.45, -0.6, 0.66], [-0.6, 0.3, 0.4]])
_LIGHTS = _LIGHTS / np.linalg.norm(_LIGHTS, axis=-1, keepdims=True)
_LIGHT_W = np.array([0.55, 0.25], np.float32)
_AMBIENT = 0.35


def normalization(obj: ArticulatedObject) -> tuple[np.ndarray, float]:
  """(center [3], scale): normalized = (object - center) * scale; closed-state bbox -> EXTENT."""
  b = obj.bounds_at(np.zeros(len(obj.joints)))
  ext = float(np.max(b[1] - b[0]))
  if not np.isfinite(ext) or ext <= 0:
    raise ValueError(f"normalization: object {obj.name} has a degenerate bounding box {b.tolist()}")
  return (b[0] + b[1]) / 2, EXTENT / ext


@dataclasses.dataclass
class RenderScene:
  """Triangles of one articulation state in the normalized frame, ready for ray casting.

  tris [F, 3, 3] float32, face_part [F] int32, normals [F, 3] float32 unit; colour sources:
  face_color [F, 3] float32 (untextured faces), face_tex [F] int32 (-1 = untextured, else a
  texture id), face_uv [F, 3, 2] float32 (face_uvb: uv0, uv1 - uv0, uv2 - uv0), lam_front /
  lam_back [F] ambient + Lambert of the face's two sides, and a flat texel pool tex_pool [T, 3] float32 with
  per-texture tex_offset / tex_h / tex_w [n_tex] int64 (so shading is one vectorized gather).
  """
  tris: np.ndarray
  face_part: np.ndarray
  normals: np.ndarray
  face_color: np.ndarray
  face_tex: np.ndarray
  face_uv: np.ndarray
  face_uvb: np.ndarray
  lam_front: np.ndarray
  lam_back: np.ndarray
  tex_pool: np.ndarray
  tex_offset: np.ndarray
  tex_h: np.ndarray
  tex_w: np.ndarray
  s: np.ndarray
  center: np.ndarray
  scale: float
  _embree: object = None

  @property
  def embree(self):
    if self._embree is None:
      self._embree = rtcs.EmbreeScene()
      TriangleMesh(self._embree, self.tris)
    return self._embree

  def __getstate__(self):  # embree scenes do not pickle; rebuild lazily
    d = dict(self.__dict__)
    d["_embree"] = None
    return d


def build_scene(obj: ArticulatedObject, s, center=None, scale=None) -> RenderScene:
  """RenderScene of obj at normalized joint values s [J]; center/scale default to
  `normalization(obj)` (pass (0, 1) to render in the raw object frame)."""
  if center is None or scale is None:
    c, sc = normalization(obj)
    center = c if center is None else center
    scale = sc if scale is None else scale
  center = np.asarray(center, np.float64)
  verts = obj.piece_vertices_at(s)
  tris, fpart, fuv, fcol, ftex = [], [], [], [], []
  pool, offs, hs, ws, tex_id = [], [], [], [], {}
  off = 0
  for p, v in zip(obj.pieces, verts):
    n = len(p.faces)
    tris.append(((v - center) * scale)[p.faces])
    fpart.append(np.full(n, p.part, np.int32))
    if p.texture is not None:
      key = id(p.texture)
      if key not in tex_id:  # pieces of one material share their texture
        tex_id[key] = len(offs)
        h, w = p.texture.shape[:2]
        pool.append(p.texture.reshape(-1, 3))
        offs.append(off)
        hs.append(h)
        ws.append(w)
        off += h * w
      ftex.append(np.full(n, tex_id[key], np.int32))
      fuv.append(p.uv[p.faces])
      fcol.append(np.broadcast_to(p.color, (n, 3)))
    else:
      ftex.append(np.full(n, -1, np.int32))
      fuv.append(np.zeros((n, 3, 2)))
      fcol.append(p.face_colors if p.face_colors is not None else np.broadcast_to(p.color, (n, 3)))
  tris = np.concatenate(tris).astype(np.float32)
  e1 = tris[:, 1].astype(np.float64) - tris[:, 0]
  e2 = tris[:, 2].astype(np.float64) - tris[:, 0]
  nrm = np.cross(e1, e2)
  nn = np.linalg.norm(nrm, axis=-1, keepdims=True)
  nrm = np.where(nn > 0, nrm / np.maximum(nn, 1e-30), 0.0)
  fuv = np.concatenate(fuv).astype(np.float32)
  uvb = np.stack([fuv[:, 0], fuv[:, 1] - fuv[:, 0], fuv[:, 2] - fuv[:, 0]], 1)
  lam = lambda n: (_AMBIENT + np.maximum(n @ _LIGHTS.T, 0.0) @ _LIGHT_W).astype(np.float32)
  return RenderScene(tris=tris, face_part=np.concatenate(fpart), normals=nrm.astype(np.float32),
                     face_uvb=uvb, lam_front=lam(nrm), lam_back=lam(-nrm),
                     face_color=np.concatenate(fcol).astype(np.float32),
                     face_tex=np.concatenate(ftex), face_uv=fuv,
                     tex_pool=(np.concatenate(pool).astype(np.float32) if pool else np.ones((1, 3), np.float32)),
                     tex_offset=np.asarray(offs, np.int64), tex_h=np.asarray(hs, np.int64),
                     tex_w=np.asarray(ws, np.int64), s=np.asarray(s, np.float64),
                     center=center, scale=float(scale))


def _shade(scene: RenderScene, prim, u, v, dirs):
  """Colours [n, 3] float32 of hits (prim [n], barycentrics u, v [n] float32, ray dirs [n, 3])."""
  base = scene.face_color[prim]
  tex = scene.face_tex[prim]
  t = np.flatnonzero(tex >= 0)
  if t.size:
    pt, tt = prim[t], tex[t]
    uvb = scene.face_uvb[pt]  # uv0, uv1 - uv0, uv2 - uv0
    uv = uvb[:, 0] + u[t, None] * uvb[:, 1] + v[t, None] * uvb[:, 2]
    h, w = scene.tex_h[tt], scene.tex_w[tt]
    col = np.minimum(((uv[:, 0] % 1.0) * w).astype(np.int64), w - 1)
    row = np.minimum((((-uv[:, 1]) % 1.0) * h).astype(np.int64), h - 1)  # v up, rows down
    base[t] = scene.tex_pool[scene.tex_offset[tt] + row * w + col]
  # The lit side is the one facing the viewer (winding does not matter); lights are fixed in
  # the world, so both sides' shading is precomputed per face.
  back = np.einsum("ij,ij->i", scene.normals[prim], dirs) > 0
  lam = np.where(back, scene.lam_back[prim], scene.lam_front[prim])
  return np.minimum(base * lam[:, None], 1.0)


def render_frame(obj_or_scene, s, extri, K, H: int, W: int) -> dict:
  """Render one frame.

  Args:
    obj_or_scene: ArticulatedObject (a scene at s in its normalized frame is built) or a
      RenderScene (then s is ignored; pass None).
    s: [J] normalized joint values in [0, 1].
    extri: [3, 4] world-to-camera (OpenCV) in the normalized frame; K: [3, 3] pixels.
    H, W: image size.
  Returns:
    dict(rgb [H, W, 3] float32 in [0, 1] (white background), depth [H, W] float32 camera z in
    normalized units (0 on background), part [H, W] int32 (-1 background, 0 base, k part k)).
  """
  H, W = int(H), int(W)
  if H <= 0 or W <= 0:
    raise ValueError(f"render_frame: image size must be positive, got {H}x{W}")
  extri = np.asarray(extri, np.float64)
  K = np.asarray(K, np.float64)
  if extri.shape != (3, 4) or K.shape != (3, 3):
    raise ValueError(f"render_frame: extri must be [3, 4] and K [3, 3], got {extri.shape}, {K.shape}")
  if not (np.all(np.isfinite(extri)) and np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0):
    raise ValueError("render_frame: non-finite camera or non-positive focal length")
  scene = obj_or_scene if isinstance(obj_or_scene, RenderScene) else build_scene(obj_or_scene, s)
  origin, dirs, zscale = pixel_rays(extri, K, H, W)
  o32 = np.empty_like(dirs)
  o32[:] = origin.astype(np.float32)
  hit = scene.embree.run(o32, dirs, output=1)
  prim = hit["primID"]
  ok = prim >= 0
  rgb = np.ones((H * W, 3), np.float32)
  depth = np.zeros(H * W, np.float32)
  part = np.full(H * W, -1, np.int32)
  if ok.any():
    p = prim[ok]
    rgb[ok] = _shade(scene, p, hit["u"][ok], hit["v"][ok], dirs[ok])
    depth[ok] = hit["tfar"][ok] * zscale[ok]
    part[ok] = scene.face_part[p]
  return dict(rgb=rgb.reshape(H, W, 3), depth=depth.reshape(H, W), part=part.reshape(H, W))


def render_views(obj_or_scene, s, extris, Ks, H, W) -> dict:
  """render_frame over views: extris [V, 3, 4], Ks [V, 3, 3] (or [3, 3]) -> dict of [V, ...]."""
  scene = obj_or_scene if isinstance(obj_or_scene, RenderScene) else build_scene(obj_or_scene, s)
  Ks = np.broadcast_to(np.asarray(Ks), (len(extris), 3, 3))
  outs = [render_frame(scene, None, e, k, H, W) for e, k in zip(extris, Ks)]
  return {key: np.stack([o[key] for o in outs]) for key in outs[0]}
