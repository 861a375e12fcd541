"""Collision geometry of the URDF links: convex pieces that do not touch other links at rest.

A simulator collides convex shapes (MuJoCo takes the convex hull of every mesh geom), so the
hull of a whole link (a cabinet's carcass) swallows its neighbours (the doors and drawers in
it) and the links interpenetrate at rest. Instead each link's points are cut into up to
`MAX_PIECES` clusters (k-means), each cluster's convex hull is one piece (thickened to
`MIN_THICKNESS` where the cluster is a flat patch of surface), and every pair of pieces of
different links is made disjoint with a gap: if no candidate direction separates the two by
`GAP`, both are clipped by parallel planes `GAP` apart across their overlap. Clipping only ever
shrinks pieces, so once a pair is separated it stays separated; at rest no two links touch.

Host-side numpy/scipy; lengths in the caller's units (the URDF's).
"""

from __future__ import annotations

import numpy as np

__all__ = [
  "MAX_PIECES",
  "MIN_POINTS_PER_PIECE",
  "MIN_THICKNESS",
  "GAP",
  "convex_pieces",
  "separate_pieces",
  "link_collision_pieces",
  "mass_properties",
]

MAX_PIECES = 12  # per link
MIN_POINTS_PER_PIECE = 40  # fewer points do not make a piece
MIN_THICKNESS = 0.01  # normalized units: a flat surface patch becomes a thin slab
GAP = 0.004  # normalized units between pieces of different links at rest
_MAX_FIT_POINTS = 5000  # k-means fit subsample


def _hull_vertices(pts: np.ndarray) -> np.ndarray | None:
  from scipy.spatial import ConvexHull, QhullError

  if pts.shape[0] < 4:
    return None
  try:
    h = ConvexHull(pts)
  except (QhullError, ValueError):
    return None
  if h.volume <= 1e-15:
    return None
  return pts[h.vertices]


def _thicken(pts: np.ndarray, thickness: float) -> np.ndarray:
  """Points of a (near) flat cluster pushed +-thickness/2 along its thinnest direction."""
  c = pts.mean(0)
  _, s, vt = np.linalg.svd(pts - c, full_matrices=False)
  n = vt[-1]
  extent = np.ptp((pts - c) @ n)
  if extent >= thickness:
    return pts
  half = 0.5 * (thickness - extent)
  return np.concatenate([pts + half * n, pts - half * n])


def _nearest(pts, cents, chunk: int = 131072):
  return np.concatenate(
    [
      ((pts[i : i + chunk, None, :] - cents[None]) ** 2).sum(-1).argmin(1)
      for i in range(0, pts.shape[0], chunk)
    ]
    or [np.zeros(0, int)]
  )


def _kmeans(pts: np.ndarray, k: int, rng, iters: int = 25) -> np.ndarray:
  """Lloyd's k-means with farthest-point seeding -> centroids [k, 3] (plain numpy: sklearn's
  threaded k-means stalls on a loaded machine and k, N are small here)."""
  cents = [pts[rng.integers(pts.shape[0])]]
  d2 = ((pts - cents[0]) ** 2).sum(-1)
  for _ in range(1, k):
    cents.append(pts[int(d2.argmax())])
    d2 = np.minimum(d2, ((pts - cents[-1]) ** 2).sum(-1))
  cents = np.asarray(cents)
  for _ in range(iters):
    lab = _nearest(pts, cents)
    new = np.stack([pts[lab == j].mean(0) if (lab == j).any() else cents[j] for j in range(k)])
    if np.allclose(new, cents):
      break
    cents = new
  return cents


def convex_pieces(
  points,
  max_pieces: int = MAX_PIECES,
  min_points: int = MIN_POINTS_PER_PIECE,
  min_thickness: float = MIN_THICKNESS,
  seed: int = 0,
) -> list:
  """Convex pieces (hull vertex arrays [k, 3]) covering a point set [N, 3]."""
  pts = np.asarray(points, np.float64).reshape(-1, 3)
  pts = pts[np.isfinite(pts).all(1)]
  if pts.shape[0] < 4:
    return []
  k = int(np.clip(pts.shape[0] // max(min_points, 1), 1, max_pieces))
  rng = np.random.default_rng(seed)
  if k == 1:
    labels = np.zeros(pts.shape[0], int)
  else:
    fit = (
      pts
      if pts.shape[0] <= _MAX_FIT_POINTS
      else pts[rng.choice(pts.shape[0], _MAX_FIT_POINTS, replace=False)]
    )
    labels = _nearest(pts, _kmeans(fit, k, rng))
  out = []
  for j in range(k):
    sel = pts[labels == j]
    if sel.shape[0] < 4:
      continue
    v = _hull_vertices(_thicken(sel, min_thickness))
    if v is not None:
      out.append(v)
  return out


def _clip(verts: np.ndarray, n: np.ndarray, c: float) -> np.ndarray | None:
  """The convex hull of verts cut to {x : n.x <= c} (None if (nearly) nothing is left)."""
  from scipy.spatial import ConvexHull

  d = verts @ n - c
  if (d <= 0).all():
    return verts
  if (d >= 0).all():
    return None
  h = ConvexHull(verts)
  keep = [verts[d <= 0]]
  edges = set()
  for tri in h.simplices:
    for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
      edges.add((min(a, b), max(a, b)))
  cuts = []
  for a, b in edges:
    if (d[a] < 0) != (d[b] < 0) and d[a] != d[b]:
      t = d[a] / (d[a] - d[b])
      cuts.append(verts[a] + t * (verts[b] - verts[a]))
  if cuts:
    keep.append(np.asarray(cuts))
  return _hull_vertices(np.concatenate(keep))


def _candidate_axes(a: np.ndarray, b: np.ndarray) -> list:
  dirs = [b.mean(0) - a.mean(0), np.eye(3)[0], np.eye(3)[1], np.eye(3)[2]]
  for p in (a, b):
    dirs.append(np.linalg.svd(p - p.mean(0), full_matrices=False)[2][-1])
  out = []
  for d in dirs:
    nd = np.linalg.norm(d)
    if nd > 1e-12:
      d = d / nd
      out.append(d if (b.mean(0) - a.mean(0)) @ d >= 0 else -d)
  return out


def separate_pieces(pieces: list, gap: float = GAP) -> list:
  """Make pieces of different links disjoint (at least `gap` apart).

  Args:
    pieces: list of (link id, hull vertices [k, 3]).
  Returns:
    the surviving (link id, vertices) pairs, pieces of different links separated by a plane
    slab of width >= gap (pieces of one link may overlap).
  """
  items = [(int(k), np.asarray(v, np.float64)) for k, v in pieces]
  alive = [True] * len(items)
  for i in range(len(items)):
    for j in range(i + 1, len(items)):
      if not (alive[i] and alive[j]) or items[i][0] == items[j][0]:
        continue
      a, b = items[i][1], items[j][1]
      if ((a.min(0) - gap > b.max(0)) | (b.min(0) - gap > a.max(0))).any():
        continue  # boxes apart
      best, best_gap = None, -np.inf
      for n in _candidate_axes(a, b):
        g = float((b @ n).min() - (a @ n).max())
        if g > best_gap:
          best, best_gap = n, g
      if best_gap >= gap:
        continue
      mid = 0.5 * (float((a @ best).max()) + float((b @ best).min()))
      ca = _clip(a, best, mid - 0.5 * gap)
      cb = _clip(b, -best, -(mid + 0.5 * gap))
      items[i] = (items[i][0], ca if ca is not None else a)
      items[j] = (items[j][0], cb if cb is not None else b)
      alive[i] &= ca is not None
      alive[j] &= cb is not None
  return [it for it, ok in zip(items, alive) if ok]


def link_collision_pieces(link_points: list, scale: float = 1.0, seed: int = 0) -> list:
  """Per link (list index = link id) its separated convex pieces: list[list[vertices]].

  link_points: per link the points [N_k, 3] at rest (URDF units = scale x normalized).
  """
  pieces = []
  for k, pts in enumerate(link_points):
    pieces += [(k, v) for v in convex_pieces(pts, min_thickness=MIN_THICKNESS * scale, seed=seed)]
  kept = separate_pieces(pieces, GAP * scale)
  out = [[] for _ in link_points]
  for k, v in kept:
    out[k].append(v)
  return out


def mass_properties(pieces: list, density: float):
  """(mass, centre of mass [3], inertia [3, 3] about it) of a union of convex pieces (their
  volumes simply add; pieces of one link overlap little). None if there are no pieces."""
  import trimesh

  ms, cs, Is = [], [], []
  for v in pieces:
    m = trimesh.convex.convex_hull(v)
    if m.volume <= 0:
      continue
    m.density = density
    ms.append(m.mass)
    cs.append(m.center_mass)
    Is.append(m.moment_inertia)
  if not ms:
    return None
  ms = np.asarray(ms)
  com = (ms[:, None] * np.asarray(cs)).sum(0) / ms.sum()
  inertia = np.zeros((3, 3))
  for m, c, I in zip(ms, cs, Is):
    d = np.asarray(c) - com
    inertia += I + m * ((d @ d) * np.eye(3) - np.outer(d, d))
  return float(ms.sum()), com, inertia
