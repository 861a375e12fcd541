"""Ground-truth renderer: RGB, depth and part labels by ray casting (embreex, single hit).

Frames: a `RenderScene` lives in the *normalized* object frame: the object frame translated so
the closed-state (s = 0) bounding-box centre is the origin and scaled so that box's largest side
is `EXTENT` (= 1). Cameras (OpenCV w2c [3, 4], K [3, 3] pixels) are given in that frame; rays go
through pixel centres (j + 0.5, i + 0.5), the rasterizer's convention.

Speed: only the rays that can hit (`candidate_pixels`: pixel centres inside a projected
triangle's box) are cast, all views of a call in one embree batch, shaded with per-face tables;
the result is bit-identical to `render_frame_reference` (every ray, the straightforward code).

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
  The embree scene, the culling boxes and the shading tables are derived from these arrays on
  first use and cached: treat a scene as read-only once rendered (build a new one instead).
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
  return RenderScene(
    tris=tris,
    face_part=np.concatenate(fpart),
    normals=nrm.astype(np.float32),
    face_uvb=uvb,
    lam_front=lam(nrm),
    lam_back=lam(-nrm),
    face_color=np.concatenate(fcol).astype(np.float32),
    face_tex=np.concatenate(ftex),
    face_uv=fuv,
    tex_pool=(np.concatenate(pool).astype(np.float32) if pool else np.ones((1, 3), np.float32)),
    tex_offset=np.asarray(offs, np.int64),
    tex_h=np.asarray(hs, np.int64),
    tex_w=np.asarray(ws, np.int64),
    s=np.asarray(s, np.float64),
    center=center,
    scale=float(scale),
  )


def _shade_reference(scene: RenderScene, prim, u, v, dirs):
  """Colours [n, 3] float32 of hits (prim [n], barycentrics u, v [n] float32, ray dirs [n, 3]).

  The straightforward version, kept as the reference twin of `_shade` (same arithmetic)."""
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


def _face_tables(scene: RenderScene) -> dict:
  """Per-face lookup tables of `_shade` as 1-D contiguous arrays (cheap `take`s), derived once
  per scene and cached on it."""
  tab = scene.__dict__.get("_tables")
  if tab is None:
    tex = scene.face_tex
    textured = tex >= 0
    tt = np.where(textured, tex, 0)
    has = len(scene.tex_offset) > 0
    one = np.ones(len(tex), np.int64)
    w = scene.tex_w[tt] if has else one
    h = scene.tex_h[tt] if has else one
    uvb = scene.face_uvb.astype(np.float32)
    tab = dict(
      all_textured=bool(textured.all()),
      any_textured=bool(textured.any()),
      textured=textured,
      uv=[np.ascontiguousarray(uvb[:, r, c]) for r in range(3) for c in range(2)],
      tex_off=scene.tex_offset[tt] if has else 0 * one,
      tex_w=w,
      tex_h=h,
      tex_wf=w.astype(np.float64),
      tex_hf=h.astype(np.float64),
      lam=np.stack([scene.lam_front, scene.lam_back], 1).reshape(-1),  # [2F]: front, back
      normals=np.ascontiguousarray(scene.normals),
      color=np.ascontiguousarray(scene.face_color),
    )
    scene.__dict__["_tables"] = tab
  return tab


def _frac(x):
  """x % 1.0 for float32 arrays, as x - floor(x): the exact fraction f of x is representable,
  so both round the same real number (f, or f + 1 for x < 0) once; the tests check it."""
  return x - np.floor(x)


def _shade(scene: RenderScene, prim, u, v, dirs):
  """`_shade_reference` with per-face tables and `take` gathers: the same float operations on
  the same values, so the colours are bit-identical (the tests check it)."""
  tab = _face_tables(scene)
  if tab["all_textured"]:
    t = None
    pt, ut, vt = prim, u, v
  elif tab["any_textured"]:
    t = np.flatnonzero(tab["textured"].take(prim))
    pt, ut, vt = prim.take(t), u.take(t), v.take(t)
  else:
    t = np.zeros(0, np.int64)
  if t is None or t.size:
    u0x, u0y, d1x, d1y, d2x, d2y = tab["uv"]
    # uv0 + u (uv1 - uv0) + v (uv2 - uv0), per component, same order as the reference
    uvx = u0x.take(pt) + ut * d1x.take(pt) + vt * d2x.take(pt)
    uvy = u0y.take(pt) + ut * d1y.take(pt) + vt * d2y.take(pt)
    w = tab["tex_w"].take(pt)
    h = tab["tex_h"].take(pt)
    col = np.minimum((_frac(uvx) * tab["tex_wf"].take(pt)).astype(np.int64), w - 1)
    row = np.minimum((_frac(-uvy) * tab["tex_hf"].take(pt)).astype(np.int64), h - 1)
    texel = scene.tex_pool.take(tab["tex_off"].take(pt) + row * w + col, axis=0)
  if t is None:
    base = texel
  else:
    base = tab["color"].take(prim, axis=0)
    if t.size:
      base[t] = texel
  back = np.einsum("ij,ij->i", tab["normals"].take(prim, axis=0), dirs) > 0
  lam = tab["lam"].take(2 * prim.astype(np.int64) + back)
  return np.minimum(base * lam[:, None], 1.0)


def _check_camera(fn, extri, K):
  extri = np.asarray(extri, np.float64)
  K = np.asarray(K, np.float64)
  if extri.shape != (3, 4) or K.shape != (3, 3):
    raise ValueError(f"{fn}: extri must be [3, 4] and K [3, 3], got {extri.shape}, {K.shape}")
  if not (np.all(np.isfinite(extri)) and np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0):
    raise ValueError(f"{fn}: non-finite camera or non-positive focal length")
  return extri, K


def _check_size(fn, H, W):
  H, W = int(H), int(W)
  if H <= 0 or W <= 0:
    raise ValueError(f"{fn}: image size must be positive, got {H}x{W}")
  return H, W


_Z_NEAR = 1e-6  # vertices closer to the camera plane than this: cast every ray of the view
_MAX_HULLS = 4096  # above this many triangles, cull with AABBs of runs of consecutive triangles


def _hulls(scene: RenderScene) -> np.ndarray:
  """[B, k, 3] float64 point sets whose convex hulls together contain every triangle: the
  triangles themselves (k = 3) or, for big meshes, the 8 corners of the AABB of each run of
  consecutive triangles (k = 8). Cached on the scene."""
  hull = scene.__dict__.get("_hulls")
  if hull is None:
    tris = scene.tris.astype(np.float64)
    F = len(tris)
    if F <= _MAX_HULLS:
      hull = tris
    else:
      n = -(-F // _MAX_HULLS)
      pad = np.concatenate([tris, np.repeat(tris[-1:], (-F) % n, 0)]).reshape(-1, 3 * n, 3)
      lo, hi = pad.min(1), pad.max(1)  # [B, 3]
      sel = np.array([[(c >> k) & 1 for k in range(3)] for c in range(8)], bool)  # [8, 3]
      hull = np.where(sel[None], hi[:, None], lo[:, None])
    scene.__dict__["_hulls"] = np.ascontiguousarray(hull)
  return hull


def candidate_pixels(scene: RenderScene, extris, Ks, H: int, W: int) -> np.ndarray:
  """Global flat indices v * H * W + i * W + j (ascending) of the pixels of views extris
  [V, 3, 4] / Ks [V, 3, 3] whose centre ray can hit the scene; all pixels of a view with some
  geometry at or behind its camera plane.

  Conservative: the ray through pixel centre (j + 0.5, i + 0.5) meets a triangle in front of
  the camera only if that centre lies in the convex hull of the triangle's projected vertices
  (perspective projection maps the triangle onto that hull), hence in its bounding box; each
  box is widened by a pixel on every side (the float32 rays and embree's test are accurate to
  ~1e-5 pixel). Every other pixel is background, exactly what casting its ray would give.
  """
  extris = np.asarray(extris, np.float64).reshape(-1, 3, 4)
  Ks = np.asarray(Ks, np.float64).reshape(-1, 3, 3)
  V = len(extris)
  hull = _hulls(scene)
  B, k = hull.shape[:2]
  if B == 0:
    return np.zeros(0, np.int64)
  c = np.matmul(hull.reshape(1, -1, 3), np.swapaxes(extris[:, :, :3], 1, 2)) + extris[:, None, :, 3]
  c = c.reshape(V, B, k, 3)  # camera frame
  z = c[..., 2]
  full = ~(z > _Z_NEAR).all(axis=(1, 2))  # [V]: cast every ray of these views
  z = np.where(full[:, None, None], 1.0, z)
  # the pixel rays' model (cameras.pixel_rays): x = fx X / Z + cx, y = fy Y / Z + cy
  x = Ks[:, 0, 0, None, None] * c[..., 0] / z + Ks[:, 0, 2, None, None]
  y = Ks[:, 1, 1, None, None] * c[..., 1] / z + Ks[:, 1, 2, None, None]
  # pixel j's centre j + 0.5 in [xmin, xmax]  <=>  j in [xmin - 0.5, xmax - 0.5]; +-1 margin
  j0 = np.floor(x.min(2) - 0.5) - 1
  j1 = np.ceil(x.max(2) - 0.5) + 1
  i0 = np.floor(y.min(2) - 0.5) - 1
  i1 = np.ceil(y.max(2) - 0.5) + 1
  keep = (j1 >= 0) & (j0 <= W - 1) & (i1 >= 0) & (i0 <= H - 1) & ~full[:, None]  # [V, B]
  vv = np.broadcast_to(np.arange(V)[:, None], keep.shape)[keep]
  j0 = np.clip(j0[keep], 0, W - 1).astype(np.int64)
  j1 = np.clip(j1[keep], 0, W - 1).astype(np.int64) + 1
  i0 = np.clip(i0[keep], 0, H - 1).astype(np.int64)
  i1 = np.clip(i1[keep], 0, H - 1).astype(np.int64) + 1
  # union of the boxes: 2-D difference array per view, then prefix sums
  W1, HW1 = W + 1, (H + 1) * (W + 1)
  base = vv * HW1
  idx = np.concatenate(
    [base + i0 * W1 + j0, base + i0 * W1 + j1, base + i1 * W1 + j0, base + i1 * W1 + j1]
  )
  # int32 counts (a prefix sum counts the boxes over a pixel: at most B)
  wts = np.repeat(np.array([1, -1, -1, 1], np.int32), len(j0))
  d = np.zeros(V * HW1, np.int32)
  np.add.at(d, idx, wts)
  d = d.reshape(V, H + 1, W + 1)
  # prefix sums over rows, then along them (np.cumsum over a strided axis is slow for many
  # views; a loop over rows has a per-row cost that only pays off then)
  if V >= 8:
    for i in range(1, H):
      d[:, i] += d[:, i - 1]
  else:
    d = np.cumsum(d, 1, dtype=np.int32)
  cover = np.cumsum(d[:, :H], 2, dtype=np.int32)[:, :, :W] > 0
  cover[full] = True
  return np.flatnonzero(cover)


def _render(scene: RenderScene, extris, Ks, H: int, W: int, cull: bool = True) -> dict:
  """All views in one embree call: only the `candidate_pixels` rays are cast (cull=False:
  every pixel's), hits are shaded together. -> dict of [V, H, W(, 3)]."""
  V = len(extris)
  n = H * W
  pix = candidate_pixels(scene, extris, Ks, H, W) if cull else np.arange(V * n)
  cut = np.searchsorted(pix, np.arange(V + 1) * n)
  dirs, zsc, org = [], [], []
  for v in range(V):  # exactly the rays of cameras.pixel_rays, view by view
    origin, d, zscale = pixel_rays(extris[v], Ks[v], H, W)
    loc = pix[cut[v] : cut[v + 1]] - v * n
    dirs.append(d.take(loc, axis=0))
    zsc.append(zscale.take(loc))
    org.append(np.broadcast_to(origin.astype(np.float32), (len(loc), 3)))
  rgb = np.ones((V * n, 3), np.float32)
  depth = np.zeros(V * n, np.float32)
  part = np.full(V * n, -1, np.int32)
  if len(pix):
    d = np.concatenate(dirs)
    zsc = np.concatenate(zsc)
    hit = scene.embree.run(np.concatenate(org), d, output=1)
    ok = np.flatnonzero(hit["primID"] >= 0)
    if ok.size:
      p = hit["primID"].take(ok)
      px = pix.take(ok)
      col = _shade(scene, p, hit["u"].take(ok), hit["v"].take(ok), d.take(ok, axis=0))
      rgb.view(_RGB)[:, 0][px] = col.view(_RGB)[:, 0]
      depth[px] = hit["tfar"].take(ok) * zsc.take(ok)
      part[px] = scene.face_part.take(p)
  return dict(rgb=rgb.reshape(V, H, W, 3), depth=depth.reshape(V, H, W), part=part.reshape(V, H, W))


_RGB = np.dtype((np.void, 12))  # one float32 rgb triple, to scatter pixels as single items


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

  Only the rays of `candidate_pixels` are cast (the rest are known background); the result
  is bit-identical to `render_frame_reference`, which casts them all.
  """
  H, W = _check_size("render_frame", H, W)
  extri, K = _check_camera("render_frame", extri, K)
  scene = obj_or_scene if isinstance(obj_or_scene, RenderScene) else build_scene(obj_or_scene, s)
  out = _render(scene, extri[None], K[None], H, W)
  return {k: v[0] for k, v in out.items()}


def raycast_views(obj_or_scene, s, extris, Ks, H, W) -> dict:
  """render_frame over views: extris [V, 3, 4], Ks [V, 3, 3] (or [3, 3]) -> dict of [V, ...].

  Same frames as a loop of `render_frame`, cast in one batch (one embree call, one shading
  pass)."""
  H, W = _check_size("raycast_views", H, W)
  extris = np.asarray(extris, np.float64)
  if extris.ndim != 3 or len(extris) == 0:
    raise ValueError(f"raycast_views: extris must be [V, 3, 4] with V >= 1, got {extris.shape}")
  Ks = np.broadcast_to(np.asarray(Ks, np.float64), (len(extris), 3, 3))
  for e, k in zip(extris, Ks):
    _check_camera("raycast_views", e, k)
  scene = obj_or_scene if isinstance(obj_or_scene, RenderScene) else build_scene(obj_or_scene, s)
  return _render(scene, extris, Ks, H, W)


def render_frame_reference(obj_or_scene, s, extri, K, H: int, W: int) -> dict:
  """The obviously-correct twin of `render_frame`: every pixel's ray cast, one frame per embree
  call, straightforward shading (`_shade_reference`). Slow; for tests."""
  H, W = _check_size("render_frame", H, W)
  extri, K = _check_camera("render_frame", extri, K)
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
    rgb[ok] = _shade_reference(scene, p, hit["u"][ok], hit["v"][ok], dirs[ok])
    depth[ok] = hit["tfar"][ok] * zscale[ok]
    part[ok] = scene.face_part[p]
  return dict(rgb=rgb.reshape(H, W, 3), depth=depth.reshape(H, W), part=part.reshape(H, W))
