"""URDF export: `<name>.urdf` + visual and convex collision meshes, gravity-aligned, and its
frame (`urdf_frame`, `read_urdf_frame`)."""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from artsplat_jax.geometry.joints import JointType, joint_info
from artsplat_jax.infer.articulate_recon import articulate_to
from artsplat_jax.infer.export.motion import joint_limits
from artsplat_jax.infer.reconstruction import Reconstruction

__all__ = [
  "URDF_DENSITY",
  "URDF_DAMPING_TIME",
  "URDF_MAX_GRAVITY_SPEED",
  "closed_target",
  "part_meshes",
  "urdf_frame",
  "read_urdf_frame",
  "write_urdf",
]

# Links get a mass from their collision pieces at this density (kg/m^3 when --metric-scale
# makes URDF lengths metres; a wooden-furniture value) ...
URDF_DENSITY = 500.0
# ... and viscous joint damping with this time constant (s): damping = (inertia about the axis,
# or mass for a slider) / tau, so a part pulled by gravity settles instead of swinging.
URDF_DAMPING_TIME = 0.1
# ... but never less than gravity's largest pull on the part (m g |r_perp| about a hinge, m g
# along a slider) over this speed (rad/s, URDF units/s: the URDF's own velocity limit, which
# simulators do not enforce): a light part far off its centre of mass would otherwise swing onto
# its limit fast enough to overshoot the simulator's soft limit constraint.
URDF_MAX_GRAVITY_SPEED = 1.0
_GRAVITY = 9.81  # the simulators' gravity, in URDF length units per s^2
_MIN_MASS = 1e-4  # a link without collision pieces still needs a positive mass to simulate


def closed_target(recon: Reconstruction) -> dict:
  """Target with every part at value 0 (the closed configuration, URDF q = 0)."""
  return {p.index: 0.0 for p in recon.parts}


def part_meshes(recon: Reconstruction, target=None, mesher=None) -> list:
  """One trimesh per link (index 0 = base, k = part k) of the Gaussians at `target`
  (default: closed), canonical frame. `mesher(means, scales, opacities) -> Trimesh` defaults
  to `geometry.surfaces.density_mesh`."""
  from artsplat_jax.geometry.surfaces import density_mesh

  mesher = mesher or density_mesh
  g = articulate_to(recon, closed_target(recon) if target is None else target)
  out = []
  for k in range(len(recon.parts) + 1):
    sel = recon.part == k
    gk = g.take(sel)
    out.append(mesher(gk.means, gk.scales, gk.opacities))
  return out


def urdf_frame(recon: Reconstruction, scale: float = 1.0) -> dict:
  """The URDF's frame: gravity-aligned (`frame.gravity_frame`: z up, object on z = 0),
  lengths x scale. Returns dict(urdf_from_canonical [4, 4] (p_urdf = scale (R p_c + t)),
  canonical_from_urdf [4, 4], up [3] canonical, up_source)."""
  from artsplat_jax.infer.frame import gravity_frame

  g = gravity_frame(recon)
  S = np.diag([scale, scale, scale, 1.0])
  u_from_c = S @ np.linalg.inv(g["canonical_from_gravity"])
  return dict(
    urdf_from_canonical=u_from_c,
    canonical_from_urdf=np.linalg.inv(u_from_c),
    up=g["up"],
    up_source=g["up_source"],
  )


def read_urdf_frame(path) -> dict:
  """The frame of a URDF we wrote: dict(camera_pose [4, 4] rigid, the `camera_0` link's pose
  in the URDF (URDF units), scale (URDF units per normalized unit), canonical_from_urdf
  [4, 4] (p_canonical = camera_pose^-1 p_urdf / scale; canonical = input camera 0))."""
  import re
  import xml.etree.ElementTree as ET

  import trimesh

  text = Path(path).read_text()
  m = re.search(r"artsplat-scale:\s*([0-9.eE+-]+)", text)
  if m is None:
    raise ValueError(f"{path}: no artsplat-scale comment (not a URDF written by artsplat)")
  scale = float(m.group(1))
  for j in ET.fromstring(text).iter("joint"):
    if j.get("name") == "camera_0_joint":
      o = j.find("origin")
      T = trimesh.transformations.euler_matrix(
        *[float(x) for x in o.get("rpy").split()], axes="sxyz"
      )
      T[:3, 3] = [float(x) for x in o.get("xyz").split()]
      C = np.diag([1 / scale] * 3 + [1.0]) @ np.linalg.inv(T)
      return dict(camera_pose=T, scale=scale, canonical_from_urdf=C)
  raise ValueError(f"{path}: no camera_0_joint (not a URDF written by artsplat)")


def _fmt(v):
  return " ".join(f"{float(x):.9g}" for x in np.asarray(v).reshape(-1))


def write_urdf(
  out_dir, recon: Reconstruction, name: str = "artsplat_object", meshes=None, scale: float = 1.0
) -> Path:
  """Write `<name>.urdf` plus `meshes/link_k.obj` (visual) and `meshes/link_k_col_i.obj`
  (convex collision pieces) into out_dir.

  Frame: gravity-aligned (`urdf_frame`): z is the estimated up, so a simulator's default
  gravity (0, 0, -g) pulls along the estimated down; the object stands on z = 0. Lengths are
  normalized units x `scale` (e.g. metres per normalized unit for a metric twin). A fixed
  `camera_0` link sits at input camera 0's pose (OpenCV axes: x right, y down, z forward),
  which is the canonical frame of joints.json / cameras.json / the PLYs (`read_urdf_frame`).

  Links: `base` (static part, index 0; fixed to the world) and `link_k` per part. Joint
  `joint_k` (revolute or prismatic) has origin = pivot (revolute; 0 for prismatic), axis =
  part axis, limits covering [min(0, observed), max(observed)] (prismatic x scale), joint
  position q = theta (rad) / d (normalized units x scale) from the closed configuration, so
  q = 0 is closed; damping from URDF_DAMPING_TIME, at least URDF_MAX_GRAVITY_SPEED's. Each
  child's visual mesh is the part at q = 0 in its link frame, so at q = 0 everything sits where
  the reconstruction is. Collision geometry: convex pieces that leave a gap to every other link at q = 0 (`infer.collision`);
  inertia from those pieces at URDF_DENSITY. A <mujoco> block lets MuJoCo's URDF importer
  find the meshes.

  meshes: optional visual meshes (canonical frame, closed configuration), one per link.
  """
  import trimesh

  from artsplat_jax.infer import collision

  if not (np.isfinite(scale) and scale > 0):
    raise ValueError(f"write_urdf: scale must be a positive number, got {scale}")
  out_dir = Path(out_dir)
  (out_dir / "meshes").mkdir(parents=True, exist_ok=True)
  fr = urdf_frame(recon, scale)
  U = fr["urdf_from_canonical"]
  Rs, tu = U[:3, :3], U[:3, 3]  # scale x rotation, translation
  R = Rs / scale
  to_u = lambda p: np.asarray(p, np.float64) @ Rs.T + tu  # noqa: E731
  meshes = part_meshes(recon) if meshes is None else meshes
  closed = articulate_to(recon, closed_target(recon)).means
  nlinks = len(recon.parts) + 1
  pts = [to_u(closed[recon.part == k]) for k in range(nlinks)]
  pieces = collision.link_collision_pieces(pts, scale)

  origins = [np.zeros(3)]
  axes = [None]
  for p in recon.parts:
    a = R @ np.asarray(p.axis, np.float64)
    axes.append(a / np.linalg.norm(a))
    origins.append(to_u(p.pivot) if joint_info(p.joint_type).has_pivot else np.zeros(3))

  def link(k, lname):
    o = origins[k]
    mesh = meshes[k].copy() if len(meshes[k].faces) else None
    if mesh is None:  # keep the link loadable: a tiny tetrahedron at its centroid
      c = closed[recon.part == k].mean(0) if (recon.part == k).any() else np.zeros(3)
      mesh = trimesh.creation.icosphere(subdivisions=0, radius=1e-3)
      mesh.apply_translation(c)
    mesh.vertices = to_u(mesh.vertices) - o
    vis = f"meshes/link_{k}.obj"
    mesh.export(out_dir / vis)
    cols = []
    for i, v in enumerate(pieces[k]):
      fn = f"meshes/link_{k}_col_{i}.obj"
      trimesh.convex.convex_hull(v - o).export(out_dir / fn)
      cols.append(fn)
    mp = collision.mass_properties([v - o for v in pieces[k]], URDF_DENSITY)
    if mp is None:
      c = (pts[k].mean(0) - o) if len(pts[k]) else np.zeros(3)
      mp = (_MIN_MASS, c, np.eye(3) * _MIN_MASS * (0.01 * scale) ** 2)
    mass, com, inertia = mp
    xml = (
      f'  <link name="{lname}">\n'
      f'    <inertial><origin xyz="{_fmt(com)}" rpy="0 0 0"/>'
      f'<mass value="{mass:.9g}"/><inertia ixx="{inertia[0, 0]:.9g}" '
      f'ixy="{inertia[0, 1]:.9g}" ixz="{inertia[0, 2]:.9g}" iyy="{inertia[1, 1]:.9g}" '
      f'iyz="{inertia[1, 2]:.9g}" izz="{inertia[2, 2]:.9g}"/></inertial>\n'
      f'    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh '
      f"filename={quoteattr(vis)}/></geometry></visual>\n"
    )
    for fn in cols:
      xml += (
        f'    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh '
        f"filename={quoteattr(fn)}/></geometry></collision>\n"
      )
    return xml + "  </link>\n", mass, com, inertia

  import trimesh.transformations as tf

  cam_rpy = tf.euler_from_matrix(R, axes="sxyz")  # camera 0's pose: rotation R, at tu
  C = fr["canonical_from_urdf"]
  xml = [
    f'<?xml version="1.0"?>\n<robot name="{name}">\n',
    "  <!-- artsplat: gravity-aligned frame, z = estimated up (from the input cameras: "
    f"{fr['up_source']}), object on z = 0.\n"
    f"       artsplat-scale: {scale:.9g} (URDF length units per normalized unit)\n"
    "       canonical_from_urdf (p_canonical = M p_urdf; canonical = input camera 0's "
    "OpenCV frame, link camera_0):\n" + "".join(f"       [{_fmt(row)}]\n" for row in C) + "  -->\n",
    '  <mujoco><compiler meshdir="." strippath="false" discardvisual="false" '
    'balanceinertia="true"/></mujoco>\n',
  ]
  base_xml = link(0, "base")[0]
  xml.append(base_xml)
  xml.append(
    '  <link name="camera_0"/>\n'
    '  <joint name="camera_0_joint" type="fixed">\n'
    '    <parent link="base"/><child link="camera_0"/>\n'
    f'    <origin xyz="{_fmt(tu)}" rpy="{_fmt(cam_rpy)}"/>\n'
    "  </joint>\n"
  )
  for k, p in enumerate(recon.parts, start=1):
    lx, mass, com, inertia = link(k, f"link_{p.index}")
    xml.append(lx)
    lo, hi = joint_limits(p)
    a = axes[k]
    jt = joint_info(p.joint_type).urdf
    if p.joint_type == JointType.REVOLUTE:
      r = com - (com @ a) * a  # COM offset from the hinge line
      eff = float(a @ inertia @ a + mass * (r @ r))
      pull = mass * _GRAVITY * float(np.linalg.norm(r))
    else:
      lo, hi = lo * scale, hi * scale
      eff = mass
      pull = mass * _GRAVITY
    damping = max(eff / URDF_DAMPING_TIME, pull / URDF_MAX_GRAVITY_SPEED)
    xml.append(
      f'  <joint name="joint_{p.index}" type="{jt}">\n'
      f'    <parent link="base"/><child link="link_{p.index}"/>\n'
      f'    <origin xyz="{_fmt(origins[k])}" rpy="0 0 0"/>\n'
      f'    <axis xyz="{_fmt(a)}"/>\n'
      f'    <limit lower="{lo:.9g}" upper="{hi:.9g}" effort="10" velocity="1"/>\n'
      f'    <dynamics damping="{damping:.9g}" friction="0"/>\n'
      f"  </joint>\n"
    )
  xml.append("</robot>\n")
  path = out_dir / f"{name}.urdf"
  path.write_text("".join(xml))
  return path
