"""Building blocks of procedural articulated objects and their PartNet-Mobility-format writer.

Geometry is built in the object frame of the URDF root (z up, x right, -y = the object's front,
units ~ metres-ish, normalized later). The writer stores meshes in PartNet-Mobility's y-up mesh
frame and adds the same fixed `base -> body` rotation that real PartNet-Mobility URDFs carry, so
procedural objects exercise exactly the loader path of real ones.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from PIL import Image

# PartNet-Mobility's root rotation rpy = (pi/2, 0, -pi/2): object = R_BASE @ mesh.
R_BASE = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_BASE_RPY = "1.570796326794897 0 -1.570796326794897"
TEX_SIZE = 96


@dataclasses.dataclass
class MeshPiece:
  """Triangles with per-vertex uv, object frame. vertices [n,3], faces [m,3], uv [n,2]."""

  vertices: np.ndarray
  faces: np.ndarray
  uv: np.ndarray
  material: str


@dataclasses.dataclass
class PartSpec:
  """One part: pieces + its joint (None for the static body).

  joint: dict(type "revolute"|"prismatic", axis [3] unit, origin [3] point on the axis, lower,
  upper) in the object frame.
  """

  name: str
  pieces: list
  joint: dict | None = None


def box(lo, hi, material, uv_scale=0.25):
  """Axis-aligned box [lo, hi] (each [3]) with 24 vertices and planar uv (1 uv unit = uv_scale)."""
  lo, hi = np.asarray(lo, float), np.asarray(hi, float)
  c = np.array(
    [
      [lo[0], lo[1], lo[2]],
      [hi[0], lo[1], lo[2]],
      [hi[0], hi[1], lo[2]],
      [lo[0], hi[1], lo[2]],
      [lo[0], lo[1], hi[2]],
      [hi[0], lo[1], hi[2]],
      [hi[0], hi[1], hi[2]],
      [lo[0], hi[1], hi[2]],
    ]
  )
  quads = [
    (0, 3, 2, 1, 2),
    (4, 5, 6, 7, 2),
    (0, 1, 5, 4, 1),
    (2, 3, 7, 6, 1),
    (1, 2, 6, 5, 0),
    (3, 0, 4, 7, 0),
  ]  # last entry: the axis the face is normal to
  verts, uvs, faces = [], [], []
  for q in quads:
    idx, ax = q[:4], q[4]
    pts = c[list(idx)]
    a, b = [i for i in range(3) if i != ax]
    verts.append(pts)
    uvs.append(np.stack([pts[:, a], pts[:, b]], 1) / uv_scale)
    o = 4 * len(faces) // 2
    faces += [[o, o + 1, o + 2], [o, o + 2, o + 3]]
  return MeshPiece(np.concatenate(verts), np.array(faces), np.concatenate(uvs), material)


def cylinder(p0, p1, radius, material, n=12, uv_scale=0.25):
  """Closed cylinder from p0 to p1 ([3] each) with n sides; uv wraps around."""
  p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
  ax = p1 - p0
  L = np.linalg.norm(ax)
  ax = ax / L
  t = np.array([1.0, 0, 0]) if abs(ax[0]) < 0.9 else np.array([0, 1.0, 0])
  u = np.cross(ax, t)
  u /= np.linalg.norm(u)
  w = np.cross(ax, u)
  ang = np.linspace(0, 2 * np.pi, n + 1)
  ring = radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w)  # [n+1, 3]
  side = np.concatenate([p0 + ring, p1 + ring])
  side_uv = (
    np.concatenate(
      [
        np.stack([ang * radius, np.zeros_like(ang)], 1),
        np.stack([ang * radius, np.full_like(ang, L)], 1),
      ]
    )
    / uv_scale
  )
  faces = []
  m = n + 1
  for i in range(n):
    faces += [[i, i + 1, m + i + 1], [i, m + i + 1, m + i]]
  verts, uvs = [side], [side_uv]
  off = 2 * m
  for cap, sign in ((p0, -1), (p1, 1)):
    cv = np.concatenate([cap[None], cap + ring[:n]])
    verts.append(cv)
    uvs.append(np.concatenate([[[0.0, 0.0]], ring[:n] @ np.stack([u, w], 1)]) / uv_scale)
    for i in range(n):
      a, b = off + 1 + i, off + 1 + (i + 1) % n
      faces.append([off, a, b] if sign > 0 else [off, b, a])
    off += n + 1
  return MeshPiece(np.concatenate(verts), np.array(faces), np.concatenate(uvs), material)


def transform_piece(piece: MeshPiece, R, t) -> MeshPiece:
  """Rigidly move a piece: v -> R v + t."""
  return MeshPiece(piece.vertices @ np.asarray(R).T + t, piece.faces, piece.uv, piece.material)


def hinge_axis(line_dir, hinge_point, panel_center, open_dir):
  """Unit axis along ±line_dir such that a small positive rotation moves the panel toward open_dir.

  All [3], object frame. The rotation moves a point at r (from the axis) by θ (axis × r).
  """
  d = np.asarray(line_dir, float) / np.linalg.norm(line_dir)
  r = np.asarray(panel_center, float) - np.asarray(hinge_point, float)
  r = r - (r @ d) * d
  return d if np.cross(d, r) @ np.asarray(open_dir, float) >= 0 else -d


# ---------------------------------------------------------------------------------------------
# Procedural textures: every texture carries mid-frequency detail so views can be matched.


def _value_noise(rng, size, cells):
  g = rng.random((cells + 1, cells + 1))
  x = np.linspace(0, cells, size, endpoint=False)
  i = x.astype(int)
  f = x - i
  f = f * f * (3 - 2 * f)
  a, b, c, d = g[i][:, i], g[i][:, i + 1], g[i + 1][:, i], g[i + 1][:, i + 1]
  fx, fy = f[None, :], f[:, None]
  return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def make_texture(rng, base_rgb, kind=None, size=TEX_SIZE) -> np.ndarray:
  """A [size, size, 3] uint8 texture around colour base_rgb [3] in [0, 1]."""
  kinds = ("wood", "noise", "stripes", "checker", "speckle", "marble")
  kind = kind or kinds[rng.integers(len(kinds))]
  base = np.asarray(base_rgb, float)
  y, x = np.mgrid[0:size, 0:size] / size
  n1 = _value_noise(rng, size, 4)
  n2 = _value_noise(rng, size, 16)
  if kind == "wood":
    f = rng.uniform(6, 14)
    v = 0.5 + 0.5 * np.sin(2 * np.pi * (f * y + 2.5 * n1))
    m = 0.75 + 0.35 * v + 0.15 * (n2 - 0.5)
  elif kind == "noise":
    m = 0.6 + 0.5 * n1 + 0.3 * (n2 - 0.5)
  elif kind == "stripes":
    f = rng.integers(3, 8)
    m = 0.75 + 0.35 * (np.sin(2 * np.pi * f * (x + 0.3 * y)) > 0) + 0.2 * (n2 - 0.5)
  elif kind == "checker":
    f = rng.integers(2, 6)
    m = 0.7 + 0.4 * (((x * f).astype(int) + (y * f).astype(int)) % 2) + 0.2 * (n2 - 0.5)
  elif kind == "speckle":
    m = 0.8 + 0.5 * (n2 > 0.75) - 0.3 * (n2 < 0.2) + 0.2 * (n1 - 0.5)
  else:  # marble
    v = np.abs(np.sin(2 * np.pi * (3 * x + 4 * n1 + 2 * n2)))
    m = 0.65 + 0.5 * v**0.5
  img = np.clip(base[None, None] * m[..., None], 0, 1)
  return (img * 255).astype(np.uint8)


def random_color(rng, palette=None):
  """An RGB colour [3] in [0, 1] from a named family (wood, white, metal, bright, dark)."""
  fam = palette or ("wood", "white", "metal", "bright", "dark")[rng.integers(5)]
  if fam == "wood":
    c = np.array([0.62, 0.42, 0.24]) * rng.uniform(0.7, 1.25)
  elif fam == "white":
    c = np.full(3, rng.uniform(0.75, 0.92)) + rng.uniform(-0.05, 0.05, 3)
  elif fam == "metal":
    c = np.full(3, rng.uniform(0.45, 0.7)) + rng.uniform(-0.03, 0.03, 3)
  elif fam == "dark":
    c = np.full(3, rng.uniform(0.12, 0.3)) + rng.uniform(-0.04, 0.04, 3)
  else:
    c = rng.uniform(0.15, 0.9, 3)
  return np.clip(c, 0.05, 0.95)


# ---------------------------------------------------------------------------------------------
# Writer: PartNet-Mobility folder layout.


def _write_obj(path: Path, pieces, mtl_name):
  lines = [f"mtllib {mtl_name}"]
  off = 1
  for p in pieces:
    mesh_v = p.vertices @ R_BASE  # object -> mesh frame: mesh = R_BASEᵀ object (row vectors)
    lines.append(f"usemtl {p.material}")
    lines += [f"v {a:.7f} {b:.7f} {c:.7f}" for a, b, c in mesh_v]
    lines += [f"vt {a:.6f} {b:.6f}" for a, b in p.uv]
    lines += [
      f"f {a + off}/{a + off} {b + off}/{b + off} {c + off}/{c + off}" for a, b, c in p.faces
    ]
    off += len(p.vertices)
  path.write_text("\n".join(lines) + "\n")


def write_object(
  out_dir, parts: list[PartSpec], materials: dict, *, category: str, seed: int
) -> Path:
  """Write parts (part 0 = static body) as a PartNet-Mobility-style folder; returns the folder.

  materials: {name: (texture uint8 [h, w, 3])}. One OBJ per part (original-k.obj, with its .mtl),
  textures in images/, mobility.urdf with `base` -> body fixed joint (PartNet-Mobility rotation)
  and one joint per moving part whose origin is a point on the axis (visual origin = -origin).
  """
  out = Path(out_dir)
  (out / "textured_objs").mkdir(parents=True, exist_ok=True)
  (out / "images").mkdir(exist_ok=True)
  for mname, tex in materials.items():
    Image.fromarray(tex).save(out / "images" / f"{mname}.png", compress_level=1)
  body_link = f"link_{len(parts) - 1}"
  urdf = [
    '<?xml version="1.0" ?>',
    f'<robot name="procedural_{category}_{seed}">',
    '\t<link name="base"/>',
  ]
  joints_xml = []
  v2 = []
  all_v = []
  for k, part in enumerate(parts):
    obj_name = f"original-{k + 1}"
    used = sorted({p.material for p in part.pieces})
    mtl = []
    for mname in used:
      mtl += [
        f"newmtl {mname}",
        "Ka 1 1 1",
        "Kd 1 1 1",
        "Ks 0 0 0",
        "d 1",
        "illum 1",
        f"map_Kd ../images/{mname}.png",
        "",
      ]
    (out / "textured_objs" / f"{obj_name}.mtl").write_text("\n".join(mtl))
    _write_obj(out / "textured_objs" / f"{obj_name}.obj", part.pieces, f"{obj_name}.mtl")
    all_v.append(np.concatenate([p.vertices for p in part.pieces]))
    link = body_link if k == 0 else f"link_{k - 1}"
    if part.joint is None:
      vis_xyz = np.zeros(3)
    else:
      # joint origin lives in the body link's frame = the mesh frame.
      o_mesh = R_BASE.T @ np.asarray(part.joint["origin"], float)
      vis_xyz = -o_mesh
    vx = " ".join(f"{x:.9g}" for x in vis_xyz)
    geom = (
      f'\t\t\t<origin xyz="{vx}"/>\n\t\t\t<geometry>\n\t\t\t\t<mesh filename='
      f'"textured_objs/{obj_name}.obj"/>\n\t\t\t</geometry>'
    )
    urdf.append(
      f'\t<link name="{link}">\n\t\t<visual name="{part.name}-{k}">\n{geom}\n'
      f"\t\t</visual>\n\t</link>"
    )
    if part.joint is not None:
      j = part.joint
      o_mesh = R_BASE.T @ np.asarray(j["origin"], float)
      a_mesh = R_BASE.T @ np.asarray(j["axis"], float)
      ox = " ".join(f"{x:.9g}" for x in o_mesh)
      ax = " ".join(f"{x:.9g}" for x in a_mesh)
      joints_xml.append(
        f'\t<joint name="joint_{k - 1}" type="{j["type"]}">\n\t\t<origin xyz="{ox}"/>\n'
        f'\t\t<axis xyz="{ax}"/>\n\t\t<child link="{link}"/>\n\t\t<parent link="{body_link}"/>\n'
        f'\t\t<limit lower="{j["lower"]:.9g}" upper="{j["upper"]:.9g}"/>\n\t</joint>'
      )
      v2.append(
        {
          "id": k - 1,
          "parent": len(parts) - 1,
          "name": part.name,
          "joint": "hinge" if j["type"] == "revolute" else "slider",
          "jointData": {
            "axis": {"origin": o_mesh.tolist(), "direction": a_mesh.tolist()},
            "limit": {"a": j["lower"], "b": j["upper"], "noLimit": False},
          },
        }
      )
  v2.append(
    {"id": len(parts) - 1, "parent": -1, "name": parts[0].name, "joint": "free", "jointData": {}}
  )
  joints_xml.append(
    f'\t<joint name="joint_{len(parts) - 1}" type="fixed">\n'
    f'\t\t<origin rpy="{_BASE_RPY}" xyz="0 0 0"/>\n\t\t<child link="{body_link}"/>\n'
    f'\t\t<parent link="base"/>\n\t</joint>'
  )
  urdf += joints_xml + ["</robot>", ""]
  (out / "mobility.urdf").write_text("\n".join(urdf))
  (out / "mobility_v2.json").write_text(json.dumps(v2))
  sem = [
    f"link_{k - 1} {'hinge' if p.joint['type'] == 'revolute' else 'slider'} {p.name}"
    for k, p in enumerate(parts)
    if p.joint is not None
  ]
  sem.append(f"{body_link} free {parts[0].name}")
  (out / "semantics.txt").write_text("\n".join(sem) + "\n")
  mv = np.concatenate(all_v) @ R_BASE
  (out / "bounding_box.json").write_text(
    json.dumps({"min": mv.min(0).tolist(), "max": mv.max(0).tolist()})
  )
  (out / "meta.json").write_text(
    json.dumps(
      {
        "model_cat": category,
        "anno_id": out.name,
        "procedural_seed": int(seed),
        "version": "procedural",
      }
    )
  )
  return out
