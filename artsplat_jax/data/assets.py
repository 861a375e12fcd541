"""PartNet-Mobility-format articulated objects: URDF (via yourdfpy) + OBJ/MTL meshes -> parts and joints.

Frames and units: everything here is in the URDF's root-link frame ("object frame", z-up for
PartNet-Mobility, whose root `base` link is rotated from the y-up mesh frame by a fixed joint) and
in the object's original units. Normalizing to a fixed extent happens in `render` / `build`.

Model of an object (what the rest of the project relies on):
- part 0 is the static base: every link with no actuated joint on its path to the root;
- part k >= 1 is moved by exactly one joint, `joints[k - 1]`; links hanging off a moving link by
  fixed joints belong to the same part;
- a joint's normalized value s in [0, 1] maps to q = lower + s (upper - lower) (URDF joint
  position); "joint values" are measured from the lower limit: q - lower (rad or length).

Kinematic chains (a joint whose parent link is moved by another joint) cannot be expressed by one
fixed axis per part, so they are rejected with a clear error. PartNet-Mobility's "slider+" helper
pattern (a prismatic joint to an empty helper link, then a continuous/revolute joint about the
same axis to the part) is resolved by `slider_plus`: keep the "prismatic" DOF (default) or the
"revolute" one and lock the other at a stated value (recorded in `ArticulatedObject.locked`), or
"reject" it.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import trimesh
import yourdfpy
from lxml import etree
from PIL import Image

from artsplat_jax.geometry.joints import URDF_TYPES, JointType, from_urdf

_URDF_NAMES = ("mobility.urdf", "object.urdf")


class AssetError(ValueError):
  """An object folder cannot be loaded; the message names the object and the file."""


@dataclasses.dataclass(frozen=True)
class Joint:
  """One actuated joint = one moving part, in the object frame, original units.

  type: JointType.REVOLUTE (also URDF continuous) / PRISMATIC (`geometry.joints.URDF_TYPES`).
  axis: [3] unit vector. pivot: [3] a point
  on the axis line. lower/upper: URDF limits (rad / length), lower < upper. child_link: the
  URDF link the joint moves (its part also holds the links fixed to it).
  """

  name: str
  type: JointType
  axis: np.ndarray
  pivot: np.ndarray
  lower: float
  upper: float
  child_link: str

  def position(self, s):
    """URDF joint position q for normalized value(s) s in [0, 1] (clipped)."""
    s = np.clip(np.asarray(s, np.float64), 0.0, 1.0)
    return self.lower + s * (self.upper - self.lower)


@dataclasses.dataclass
class Piece:
  """One rigid renderable mesh of one part, in its link's frame (visual origin applied).

  vertices [n, 3] float64, faces [m, 3] int, uv [n, 2] or None, texture [h, w, 3] float32 in
  [0, 1] or None, color [3] float32 (used when there is no texture), face_colors [m, 3] or None.
  """

  part: int
  link: str
  file: str
  vertices: np.ndarray
  faces: np.ndarray
  uv: np.ndarray | None
  texture: np.ndarray | None
  color: np.ndarray
  face_colors: np.ndarray | None = None


class ArticulatedObject:
  """A loaded articulated object (see module docstring). Build with `load_object`."""

  def __init__(self, folder, name, urdf, joints, part_links, pieces, locked):
    self.folder = Path(folder)
    self.name = name
    self.urdf = urdf
    self.joints: list[Joint] = joints
    self.part_links: list[list[str]] = part_links
    self.pieces: list[Piece] = pieces
    self.locked: dict[str, float] = locked
    self._tf_cache = {}

  @property
  def num_parts(self) -> int:
    """Parts including the base: len(joints) + 1."""
    return len(self.joints) + 1

  def _check_s(self, s):
    s = np.zeros(len(self.joints)) if s is None else np.asarray(s, np.float64).reshape(-1)
    if s.shape[0] != len(self.joints):
      raise ValueError(
        f"object {self.name}: expected {len(self.joints)} joint values, got shape {np.shape(s)}"
      )
    if not np.all(np.isfinite(s)):
      raise ValueError(f"object {self.name}: non-finite joint values {s}")
    return np.clip(s, 0.0, 1.0)

  def joint_values(self, s) -> np.ndarray:
    """[J] joint values measured from the lower limit: θ (rad) or d (original units)."""
    s = self._check_s(s)
    return np.array([j.position(si) - j.lower for j, si in zip(self.joints, s)], np.float64)

  def cfg(self, s) -> dict:
    """yourdfpy configuration {joint name: q} for normalized values s [J] (+ locked joints)."""
    s = self._check_s(s)
    cfg = dict(self.locked)
    for j, si in zip(self.joints, s):
      cfg[j.name] = float(j.position(si))
    return cfg

  def link_transforms(self, s) -> dict:
    """{link name: [4, 4] link-to-object transform} at normalized joint values s [J]."""
    s = self._check_s(s)
    key = tuple(np.round(s, 12))
    if key in self._tf_cache:
      return self._tf_cache[key]
    self.urdf.update_cfg(self.cfg(s))
    base = self.urdf.base_link
    tfs = {
      l: np.array(self.urdf.get_transform(l, base), np.float64)
      for links in self.part_links
      for l in links
    }
    if len(self._tf_cache) > 64:
      self._tf_cache.clear()
    self._tf_cache[key] = tfs
    return tfs

  def piece_vertices_at(self, s) -> list[np.ndarray]:
    """Object-frame vertices [n_i, 3] of every piece at normalized joint values s [J]."""
    tfs = self.link_transforms(s)
    out = []
    for p in self.pieces:
      T = tfs[p.link]
      out.append(p.vertices @ T[:3, :3].T + T[:3, 3])
    return out

  def meshes_at(self, s) -> list[trimesh.Trimesh]:
    """Per-part meshes at s [J] in [0, 1]: index 0 static base, k = part k (= joint k-1).

    Object frame, original units, geometry only (process=False, so vertex order is the
    concatenation of the part's pieces in file order). A part without geometry is an empty mesh.
    """
    verts = self.piece_vertices_at(s)
    out = []
    for k in range(self.num_parts):
      vs, fs, off = [], [], 0
      for p, v in zip(self.pieces, verts):
        if p.part == k:
          vs.append(v)
          fs.append(p.faces + off)
          off += len(v)
      if vs:
        out.append(trimesh.Trimesh(np.concatenate(vs), np.concatenate(fs), process=False))
      else:
        out.append(trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), process=False))
    return out

  def bounds_at(self, s) -> np.ndarray:
    """[2, 3] axis-aligned (min, max) of all geometry at s, object frame."""
    v = np.concatenate(self.piece_vertices_at(s))
    return np.stack([v.min(0), v.max(0)])

  def joint_types(self) -> np.ndarray:
    return np.array([j.type for j in self.joints], np.int32)

  def __repr__(self):
    js = ", ".join(f"{j.name}:{'RP'[j.type - 1]}" for j in self.joints)
    return f"ArticulatedObject({self.name}, parts={self.num_parts}, joints=[{js}])"


def _find_urdf(folder: Path) -> Path:
  for n in _URDF_NAMES:
    if (folder / n).is_file():
      return folder / n
  raise AssetError(f"object {folder.name}: no {' or '.join(_URDF_NAMES)} in {folder}")


def _resolve_mesh_path(folder: Path, name: str, filename: str) -> Path:
  """Mesh path inside the object folder; rejects absolute/escaping paths and missing files."""
  fn = filename
  for prefix in ("package://", "file://"):
    if fn.startswith(prefix):
      fn = fn[len(prefix) :]
  p = (folder / fn).resolve()
  root = folder.resolve()
  if not p.is_relative_to(root):
    raise AssetError(f"object {name}: mesh path {filename!r} leaves the object folder {folder}")
  if not p.is_file():
    raise AssetError(f"object {name}: missing mesh file {filename!r} ({p})")
  return p


def _parse_mtl_textures(obj_path: Path, folder: Path, name: str) -> dict:
  """{material name: texture image path} from the .mtl files an OBJ names (map_Kd lines).

  trimesh's resolver refuses `../images/x.png`, which is how PartNet-Mobility references its
  textures, so texture paths are resolved here, relative to the .mtl and inside the folder.
  """
  out = {}
  if obj_path.suffix.lower() != ".obj":
    return out
  mtls = []
  with open(obj_path, "r", errors="replace") as f:
    for line in f:
      if line.startswith("mtllib"):
        mtls += line.split()[1:]
  for m in mtls:
    mp = (obj_path.parent / m).resolve()
    if not mp.is_relative_to(folder.resolve()):
      raise AssetError(
        f"object {name}: material file {m!r} of {obj_path.name} leaves the object folder"
      )
    if not mp.is_file():
      continue  # trimesh falls back to a default material too; colour stays the default grey
    cur = None
    for line in mp.read_text(errors="replace").splitlines():
      tok = line.strip().split()
      if not tok:
        continue
      if tok[0] == "newmtl":
        cur = " ".join(tok[1:])
      elif tok[0] == "map_Kd" and cur is not None:
        tex = (mp.parent / tok[-1]).resolve()
        if not tex.is_relative_to(folder.resolve()):
          raise AssetError(
            f"object {name}: texture {tok[-1]!r} in {mp.name} leaves the object folder"
          )
        if not tex.is_file():
          raise AssetError(f"object {name}: missing texture {tok[-1]!r} named in {mp.name}")
        out[cur] = tex
  return out


def _material_of(geom, textures: dict):
  """(uv, texture [h, w, 3] float32 | None, color [3], face_colors | None) of a trimesh geometry.

  textures: {material name: image path} from `_parse_mtl_textures` (used when trimesh did not
  load the image itself).
  """
  color = np.array([0.7, 0.7, 0.7], np.float32)
  vis = geom.visual
  uv, tex, fcol = None, None, None
  if isinstance(vis, trimesh.visual.texture.TextureVisuals):
    mat = vis.material
    img = None
    if isinstance(mat, trimesh.visual.material.PBRMaterial):
      img = mat.baseColorTexture
      if mat.baseColorFactor is not None:
        color = np.asarray(mat.baseColorFactor[:3], np.float32) / 255.0
    elif mat is not None:
      img = getattr(mat, "image", None)
      diff = getattr(mat, "diffuse", None)
      if diff is not None:
        color = np.asarray(diff[:3], np.float32) / 255.0
    if img is None and mat is not None and getattr(mat, "name", None) in textures:
      img = Image.open(textures[mat.name])
    if img is not None and vis.uv is not None and len(vis.uv) == len(geom.vertices):
      tex = np.asarray(img.convert("RGB"), np.float32) / 255.0
      uv = np.asarray(vis.uv, np.float64)
  elif isinstance(vis, trimesh.visual.color.ColorVisuals) and vis.defined:
    fcol = np.asarray(vis.face_colors[:, :3], np.float32) / 255.0
  return uv, tex, color, fcol


def _load_mesh_file(path: Path, name: str):
  """All geometries of one mesh file as a list of trimesh.Trimesh (materials kept)."""
  try:
    loaded = trimesh.load(str(path), process=False)
  except Exception as e:  # trimesh raises many types on bad files
    raise AssetError(f"object {name}: cannot read mesh {path}: {e}") from e
  if isinstance(loaded, trimesh.Scene):
    geoms = [g for g in loaded.dump(concatenate=False) if isinstance(g, trimesh.Trimesh)]
  elif isinstance(loaded, trimesh.Trimesh):
    geoms = [loaded]
  else:
    geoms = []
  geoms = [g for g in geoms if len(g.faces) > 0]
  if not geoms:
    raise AssetError(f"object {name}: mesh file {path} has no triangles")
  return geoms


def _unit(v, what):
  v = np.asarray(v, np.float64)
  n = np.linalg.norm(v)
  if not np.isfinite(n) or n < 1e-12:
    raise AssetError(f"{what}: zero or invalid axis {v}")
  return v / n


def load_object(
  folder,
  *,
  continuous_range=(-math.pi, math.pi),
  slider_plus="prismatic",
  slider_plus_lock=0.0,
  load_meshes=True,
) -> ArticulatedObject:
  """Load a PartNet-Mobility-format object folder (mobility.urdf + textured_objs/).

  Args:
    folder: object folder (also the procedural generator's output).
    continuous_range: (lower, upper) rad given to `continuous` joints (no URDF limits).
    slider_plus: "prismatic" | "revolute" | "reject": which DOF of a slider+ (prismatic ->
      helper link -> continuous/revolute) is the part's joint; the other one is locked.
    slider_plus_lock: the locked DOF's position: for a locked rotation this angle (rad, clipped
      to its range); a locked slide sits at its lower limit.
    load_meshes: False skips mesh files (joints and part structure only).

  Returns: ArticulatedObject (joints in the root-link frame, original units).
  Raises AssetError (a ValueError) naming the object and file for bad XML, missing or escaping
  mesh paths, unsupported joints or chains.

  Steps (each its own function, in this order, so errors come in this order too): check the
  arguments, parse the URDF, validate its joint types, resolve which joint moves each link
  (slider+ helpers, chains), the joints' frames, the mesh pieces.
  """
  folder = Path(folder)
  name = folder.name
  continuous = _check_arguments(folder, continuous_range, slider_plus)
  urdf_path, urdf = _parse_urdf(folder)
  _validate_joint_types(urdf.robot, f"object {name} ({urdf_path.name})")
  limits = _Limits(continuous, f"object {name} ({urdf_path.name})")
  part_joint, locked = _resolve_part_joints(urdf, name, limits, slider_plus, slider_plus_lock)
  # Joints: one per moving part, in URDF joint order (stable numbering).
  moving = [
    j
    for j in urdf.robot.joints
    if j.type != "fixed" and j.name not in locked and any(pj is j for pj in part_joint.values())
  ]
  joints = _joint_frames(urdf, moving, locked, limits, name)
  part_of_link = _part_of_link(part_joint, moving)
  part_links = [[] for _ in range(len(joints) + 1)]
  for link in urdf.robot.links:
    part_links[part_of_link[link.name]].append(link.name)
  pieces = []
  if load_meshes:
    pieces = _load_pieces(urdf.robot, part_of_link, folder)
    if not pieces:
      raise AssetError(f"object {name}: no visual meshes in {urdf_path.name}")
  return ArticulatedObject(folder, name, urdf, joints, part_links, pieces, locked)


def _check_arguments(folder: Path, continuous_range, slider_plus) -> tuple:
  """The folder exists and the options are valid -> continuous_range as (lower, upper) floats."""
  if not folder.is_dir():
    raise AssetError(f"object {folder.name}: folder {folder} does not exist")
  if slider_plus not in ("prismatic", "revolute", "reject"):
    raise ValueError(
      f"load_object: slider_plus must be prismatic|revolute|reject, got {slider_plus!r}"
    )
  lo_c, hi_c = map(float, continuous_range)
  if not lo_c < hi_c:
    raise ValueError(f"load_object: continuous_range must be increasing, got {continuous_range}")
  return lo_c, hi_c


def _parse_urdf(folder: Path):
  """(urdf path, yourdfpy.URDF without meshes) of an object folder; AssetError on bad XML."""
  name = folder.name
  urdf_path = _find_urdf(folder)
  try:  # strict parse first: yourdfpy silently falls back to lxml's recover mode
    etree.parse(str(urdf_path), etree.XMLParser(recover=False))
  except etree.XMLSyntaxError as e:
    raise AssetError(f"object {name}: cannot parse {urdf_path}: bad XML: {e}") from e
  try:
    urdf = yourdfpy.URDF.load(
      str(urdf_path),
      load_meshes=False,
      build_scene_graph=True,
      build_collision_scene_graph=False,
      load_collision_meshes=False,
    )
  except Exception as e:  # lxml / yourdfpy validation errors
    raise AssetError(f"object {name}: cannot parse {urdf_path}: {type(e).__name__}: {e}") from e
  return urdf_path, urdf


def _validate_joint_types(robot, where: str) -> None:
  for j in robot.joints:
    if j.type not in URDF_TYPES:
      raise AssetError(f"{where}: joint {j.name} has unsupported type {j.type!r}")


class _Limits:
  """limits(urdf joint) -> (lower, upper): the URDF limits (finite, increasing) or, for a
  continuous joint, the continuous range. where: "object NAME (FILE)" for the errors."""

  def __init__(self, continuous: tuple, where: str):
    self.continuous, self.where = continuous, where

  def __call__(self, j) -> tuple:
    if j.type == "continuous":
      return self.continuous
    if j.limit is None or j.limit.lower is None or j.limit.upper is None:
      raise AssetError(f"{self.where}: joint {j.name} ({j.type}) has no limits")
    lo, hi = float(j.limit.lower), float(j.limit.upper)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
      raise AssetError(f"{self.where}: joint {j.name} has bad limits [{lo}, {hi}]")
    return lo, hi


def _actuated_path(link: str, joints_by_child: dict, name: str) -> list:
  """Actuated URDF joints from the root down to `link` (root first)."""
  path = []
  seen = set()
  while link in joints_by_child:
    if link in seen:
      raise AssetError(f"object {name}: kinematic loop at link {link}")
    seen.add(link)
    j = joints_by_child[link]
    if j.type != "fixed":
      path.append(j)
    link = j.parent
  return path[::-1]


def _resolve_part_joints(urdf, name, limits, slider_plus, slider_plus_lock):
  """Which URDF joint moves each link -> ({link: joint | None (base)}, {locked joint: q}).

  A slider+ (see module docstring) keeps one DOF and locks the other; a longer chain of
  actuated joints raises AssetError.
  """
  robot = urdf.robot
  joints_by_child = {j.child: j for j in robot.joints}
  locked: dict[str, float] = {}
  part_joint: dict[str, object] = {}  # link -> the URDF joint that moves its part (or None)
  visual_links = {l.name for l in robot.links if l.visuals}
  for ln in [l.name for l in robot.links]:
    path = _actuated_path(ln, joints_by_child, name)
    path = [j for j in path if j.name not in locked]
    if len(path) == 2 and _is_slider_plus(urdf, path, visual_links):
      pri, rot = path
      if slider_plus == "reject":
        raise AssetError(
          f"object {name}: link {ln} is a slider+ (prismatic {pri.name} + "
          f"{rot.type} {rot.name}); rejected by slider_plus='reject'"
        )
      if slider_plus == "prismatic":
        lo, hi = limits(rot)
        locked[rot.name] = float(np.clip(slider_plus_lock, lo, hi))
        path = [pri]
      else:
        locked[pri.name] = limits(pri)[0]
        path = [rot]
    elif len(path) >= 2:
      raise AssetError(
        f"object {name}: link {ln} is moved by a chain of joints "
        f"{[j.name for j in path]} (a joint whose parent moves); chains are not "
        f"supported"
      )
    part_joint[ln] = path[0] if path else None
  return part_joint, locked


def _joint_frames(urdf, moving, locked, limits, name) -> list[Joint]:
  """The moving URDF joints as `Joint`s: axis and pivot in the root-link frame, taken with
  every joint at its lower limit (locked ones at their locked value)."""
  base = urdf.base_link
  urdf.update_cfg({**{j.name: limits(j)[0] for j in moving}, **locked})
  joints = []
  for j in moving:
    lo, hi = limits(j)
    T_parent = np.array(urdf.get_transform(j.parent, base), np.float64)
    T = T_parent @ np.asarray(j.origin if j.origin is not None else np.eye(4), np.float64)
    axis = _unit(
      T[:3, :3]
      @ _unit(j.axis if j.axis is not None else [1, 0, 0], f"object {name} joint {j.name}"),
      f"object {name} joint {j.name}",
    )
    jtype = from_urdf(j.type)  # j.type is not "fixed": moving joints only
    joints.append(
      Joint(
        name=j.name,
        type=jtype,
        axis=axis,
        pivot=T[:3, 3].copy(),
        lower=lo,
        upper=hi,
        child_link=j.child,
      )
    )
  return joints


def _part_of_link(part_joint: dict, moving: list) -> dict:
  """{link name: part index} (0 base, k = moved by moving[k - 1])."""
  part_of_joint = {j.name: k + 1 for k, j in enumerate(moving)}
  return {ln: 0 if pj is None else part_of_joint[pj.name] for ln, pj in part_joint.items()}


def _load_pieces(robot, part_of_link: dict, folder: Path) -> list[Piece]:
  """Every visual mesh of every link as `Piece`s (link frame, visual origin and scale
  applied), in link then visual then file-geometry order; each file is read once."""
  name = folder.name
  pieces = []
  cache = {}
  for link in robot.links:
    part = part_of_link[link.name]
    for vis in link.visuals:
      geom = vis.geometry
      if geom is None or geom.mesh is None:
        raise AssetError(
          f"object {name}: link {link.name} visual {vis.name} is not a mesh "
          f"(primitives are not supported)"
        )
      path = _resolve_mesh_path(folder, name, geom.mesh.filename)
      if path not in cache:
        cache[path] = (_load_mesh_file(path, name), _parse_mtl_textures(path, folder, name))
      T = np.asarray(vis.origin if vis.origin is not None else np.eye(4), np.float64)
      scale = geom.mesh.scale
      S = np.ones(3) if scale is None else np.broadcast_to(np.asarray(scale, np.float64), (3,))
      geoms, textures = cache[path]
      for g in geoms:
        uv, tex, color, fcol = _material_of(g, textures)
        v = (np.asarray(g.vertices, np.float64) * S) @ T[:3, :3].T + T[:3, 3]
        pieces.append(
          Piece(
            part=part,
            link=link.name,
            file=str(path.relative_to(folder.resolve())),
            vertices=v,
            faces=np.asarray(g.faces, np.int64),
            uv=uv,
            texture=tex,
            color=color,
            face_colors=fcol,
          )
        )
  return pieces


def _is_slider_plus(urdf, path, visual_links) -> bool:
  """prismatic -> empty helper link -> revolute/continuous about a parallel axis."""
  pri, rot = path
  if pri.type != "prismatic" or rot.type not in ("revolute", "continuous"):
    return False
  if rot.parent != pri.child or pri.child in visual_links:
    return False
  base = urdf.base_link
  Tp = np.array(urdf.get_transform(pri.parent, base)) @ np.asarray(
    pri.origin if pri.origin is not None else np.eye(4)
  )
  Tr = np.array(urdf.get_transform(rot.parent, base)) @ np.asarray(
    rot.origin if rot.origin is not None else np.eye(4)
  )
  a = Tp[:3, :3] @ np.asarray(pri.axis, float)
  b = Tr[:3, :3] @ np.asarray(rot.axis, float)
  a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
  return abs(abs(float(a @ b)) - 1.0) < 1e-6
