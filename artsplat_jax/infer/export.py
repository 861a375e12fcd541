"""Exports of a Reconstruction: 3DGS PLY, joints.json, cameras.json, URDF (+ meshes), GIF and
MP4 sweeps and orbits, axis-overlay PNGs. JSON files are strict JSON (`io_json`: null, never NaN).

Frames and units: everything is in the canonical frame of the first input camera (OpenCV axes:
x right, y down, z forward; world-to-camera extrinsics), lengths in normalized units (divided by
r̄, the mean distance of the foreground from that camera), angles in radians.
"""

from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from plyfile import PlyData, PlyElement

from artsplat_jax import io_json
from artsplat_jax.geometry.joints import JointType, joint_info
from artsplat_jax.infer.articulate_recon import _filled_values, articulate_to, part_targets
from artsplat_jax.infer.reconstruction import Reconstruction
from artsplat_jax.infer.reconstruction_file import save_reconstruction

__all__ = [
  "write_ply",
  "read_ply",
  "joints_dict",
  "write_joints_json",
  "cameras_dict",
  "write_cameras_json",
  "part_meshes",
  "write_urdf",
  "write_animation",
  "sweep_targets",
  "unobserved_motion",
  "motion_note",
  "write_sweep",
  "write_orbit",
  "write_sweep_gif",
  "write_orbit_gif",
  "write_axis_overlays",
  "orbit_cameras",
  "export_all",
  "EXPORT_OUTPUTS",
  "urdf_frame",
  "read_urdf_frame",
  "URDF_DENSITY",
  "URDF_DAMPING_TIME",
]

# What `export_all` writes into its folder (glob patterns; folders count as a whole). The CLI's
# --overwrite removes exactly these before writing, and counts them after.
EXPORT_OUTPUTS = (
  "gaussians_state*.ply",
  "joints.json",
  "cameras.json",
  "urdf",
  "sweep.gif",
  "sweep.mp4",
  "orbit.gif",
  "orbit.mp4",
  "axes",
  "reconstruction.npz",
)

_PLY_SH_DEGREE = 3  # the INRIA layout stores degree <= 3 (16 coefficients per channel)


def _logit(p):
  p = np.clip(np.asarray(p, np.float64), 1e-6, 1 - 1e-6)
  return np.log(p / (1 - p))


def write_ply(path, gaussians: dict) -> Path:
  """Write Gaussians as a binary little-endian 3DGS PLY in the INRIA layout.

  Properties: x y z, nx ny nz (zeros), f_dc_0..2, f_rest_0..44 (degree 3, channel-major:
  f_rest_{c*15 + k-1} = coefficient k of channel c), opacity (logit), scale_0..2 (log of the
  std devs), rot_0..3 (w x y z, unit). SH beyond degree 3 is dropped; missing degrees are 0.
  With a `part` entry, one more property `part` follows rot_3: the Gaussian's part label
  (0 = static base, k = part k of joints.json), stored as float32 like every other property so
  readers that assume a uniform float layout still parse the file (3DGS viewers ignore
  properties they do not know).

  Args:
    gaussians: dict(means [N,3], quats [N,4] wxyz, scales [N,3], opacities [N], sh [N,K,3],
      optional part [N] int).
  """
  means = np.asarray(gaussians["means"], np.float32).reshape(-1, 3)
  n = means.shape[0]
  sh = np.asarray(gaussians["sh"], np.float32).reshape(n, -1, 3)
  k = (_PLY_SH_DEGREE + 1) ** 2
  full = np.zeros((n, k, 3), np.float32)
  full[:, : min(k, sh.shape[1])] = sh[:, :k]
  quats = np.asarray(gaussians["quats"], np.float64).reshape(n, 4)
  quats = quats / np.maximum(np.linalg.norm(quats, axis=-1, keepdims=True), 1e-12)
  scales = np.asarray(gaussians["scales"], np.float64).reshape(n, 3)
  names = (
    ["x", "y", "z", "nx", "ny", "nz"]
    + [f"f_dc_{i}" for i in range(3)]
    + [f"f_rest_{i}" for i in range(3 * (k - 1))]
    + ["opacity"]
    + [f"scale_{i}" for i in range(3)]
    + [f"rot_{i}" for i in range(4)]
  )
  cols = [
    means,
    np.zeros((n, 3)),
    full[:, 0, :],
    full[:, 1:, :].transpose(0, 2, 1).reshape(n, -1),
    _logit(gaussians["opacities"]).reshape(n, 1),
    np.log(np.maximum(scales, 1e-12)),
    quats,
  ]
  if gaussians.get("part") is not None:
    names.append("part")
    cols.append(np.asarray(gaussians["part"]).reshape(n, 1))
  data = np.concatenate([np.asarray(c, np.float32).reshape(n, -1) for c in cols], 1)
  arr = np.empty(n, dtype=[(nm, "f4") for nm in names])
  for i, nm in enumerate(names):
    arr[nm] = data[:, i]
  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  PlyData([PlyElement.describe(arr, "vertex")], text=False).write(str(path))
  return path


def read_ply(path) -> dict:
  """Read a 3DGS PLY (INRIA layout) back into activated parameters.

  Returns dict(means [N,3], quats [N,4] wxyz unit, scales [N,3], opacities [N], sh [N,K,3],
  and part [N] int32 if the file has our `part` property) with K = 1 + (number of f_rest
  fields) / 3.
  """
  v = PlyData.read(str(path))["vertex"].data
  names = v.dtype.names
  for req in ("x", "y", "z", "f_dc_0", "opacity", "scale_0", "rot_0"):
    if req not in names:
      raise ValueError(f"read_ply: {path} lacks the 3DGS property {req!r}")
  n = v.shape[0]
  col = lambda nm: np.asarray(v[nm], np.float32)  # noqa: E731
  rest = sorted((nm for nm in names if nm.startswith("f_rest_")), key=lambda s: int(s[7:]))
  k = 1 + len(rest) // 3
  sh = np.zeros((n, k, 3), np.float32)
  sh[:, 0] = np.stack([col(f"f_dc_{i}") for i in range(3)], -1)
  if rest:
    sh[:, 1:] = np.stack([col(nm) for nm in rest], -1).reshape(n, 3, k - 1).transpose(0, 2, 1)
  quats = np.stack([col(f"rot_{i}") for i in range(4)], -1)
  quats /= np.maximum(np.linalg.norm(quats, axis=-1, keepdims=True), 1e-12)
  out = dict(
    means=np.stack([col("x"), col("y"), col("z")], -1),
    quats=quats,
    scales=np.exp(np.stack([col(f"scale_{i}") for i in range(3)], -1)),
    opacities=1.0 / (1.0 + np.exp(-col("opacity"))),
    sh=sh,
  )
  if "part" in names:
    out["part"] = np.rint(col("part")).astype(np.int32)
  return out


# ----------------------------------------------------------------------------- JSON
_FRAME = (
  "canonical: OpenCV camera frame of input image 0 (state 0, view 0), x right, y down, "
  "z forward; lengths in normalized units (object units / rbar)"
)


def _floats(a):
  return [float(x) if np.isfinite(x) else None for x in np.asarray(a, np.float64).reshape(-1)]


def unobserved_motion(recon: Reconstruction, tol: float = 1e-6) -> list:
  """Indices of the parts whose value is the same at every input state as far as observed
  (a part seen in one state only, or not moving): the input states show no motion for them,
  so their per-state PLYs coincide and a sweep between the states would not move them."""
  vals = _filled_values(recon)
  return [p.index for p, v in zip(recon.parts, vals) if float(np.ptp(v)) <= tol]


def motion_note(recon: Reconstruction) -> str | None:
  """What the exports do about parts without observed motion (None if every part moved)."""
  still = unobserved_motion(recon)
  if not still:
    return None
  sweep = (
    "the sweep moves {} over the estimated range instead, from closed to the observed "
    "value (the URDF limits)"
  )
  if len(still) == len(recon.parts):
    return (
      "no part moved between the input states as observed (each was seen in one input "
      "state only, or kept its value): gaussians_state*.ply are therefore identical, and "
      + sweep.format("each part")
    )
  many = len(still) > 1
  return (
    f"part{'s' if many else ''} {', '.join(map(str, still))}: no motion between the input "
    "states observed (seen in one input state only, or kept the same value): "
    + sweep.format("them" if many else "it")
  )


def joints_dict(recon: Reconstruction, rbar: float | None = None) -> dict:
  """The joints.json content (see docs/formats.md). `message` joins the reconstruction's own
  message and `motion_note`."""
  parts = []
  for p in recon.parts:
    parts.append(
      dict(
        index=p.index,
        type=p.type_name,
        axis=_floats(p.axis),
        pivot=_floats(p.pivot) if joint_info(p.joint_type).has_pivot else None,
        values=_floats(p.values),
        value_unit=joint_info(p.joint_type).unit,
        num_gaussians=p.support,
        confidence=float(p.confidence),
        warning=p.warning,
        diagnostics={
          k: (float(v) if isinstance(v, (int, float, np.floating)) else v)
          for k, v in p.diagnostics.items()
        },
      )
    )
  return dict(
    format="artsplat-joints/1",
    frame=_FRAME,
    num_states=recon.num_states,
    rbar=None if rbar is None else float(rbar),
    static=not recon.parts,
    message=" ".join(m for m in (recon.message, motion_note(recon)) if m) or None,
    parts=parts,
  )


def write_joints_json(path, recon: Reconstruction, rbar: float | None = None) -> Path:
  return io_json.write(path, joints_dict(recon, rbar), indent=2)


def cameras_dict(recon: Reconstruction, files=None) -> dict:
  """The cameras.json content: per input image world-to-camera 4x4 and intrinsics (pixels)."""
  s_, v_ = recon.extrinsics.shape[:2]
  cams = []
  for s in range(s_):
    for v in range(v_):
      w2c = np.eye(4)
      w2c[:3] = recon.extrinsics[s, v]
      cams.append(
        dict(
          state=s,
          view=v,
          file=None if files is None else str(files[s][v]),
          world_to_camera=w2c.tolist(),
          intrinsics=np.asarray(recon.intrinsics[s, v], float).tolist(),
          width=recon.width,
          height=recon.height,
        )
      )
  return dict(
    format="artsplat-cameras/1",
    frame=_FRAME,
    pixel_convention="pixel (row i, col j) has its centre at (j + 0.5, i + 0.5)",
    image_size=[recon.height, recon.width],
    cameras=cams,
  )


def write_cameras_json(path, recon: Reconstruction, files=None) -> Path:
  return io_json.write(path, cameras_dict(recon, files), indent=2)


# ----------------------------------------------------------------------------- URDF
# Links get a mass from their collision pieces at this density (kg/m^3 when --metric-scale
# makes URDF lengths metres; a wooden-furniture value) ...
URDF_DENSITY = 500.0
# ... and viscous joint damping with this time constant (s): damping = (inertia about the axis,
# or mass for a slider) / tau, so a part pulled by gravity settles instead of swinging.
URDF_DAMPING_TIME = 0.1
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
    out.append(mesher(g["means"][sel], g["scales"][sel], g["opacities"][sel]))
  return out


def _limits(part) -> tuple[float, float]:
  v = np.asarray(part.values, np.float64)
  v = v[np.isfinite(v)]
  lo = min(0.0, float(v.min()) if v.size else 0.0)
  hi = max(float(v.max()) if v.size else 0.0, lo + 1e-3)
  return lo, hi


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
  q = 0 is closed; damping from URDF_DAMPING_TIME. Each child's visual mesh is the part at
  q = 0 in its link frame, so at q = 0 everything sits where the reconstruction is. Collision
  geometry: convex pieces that leave a gap to every other link at q = 0 (`infer.collision`);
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
  closed = articulate_to(recon, closed_target(recon))["means"]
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
    lo, hi = _limits(p)
    a = axes[k]
    jt = joint_info(p.joint_type).urdf
    if p.joint_type == JointType.REVOLUTE:
      r = com - (com @ a) * a  # COM offset from the hinge line
      eff = float(a @ inertia @ a + mass * (r @ r))
    else:
      lo, hi = lo * scale, hi * scale
      eff = mass
    damping = eff / URDF_DAMPING_TIME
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


# ----------------------------------------------------------------------------- images
def _to_uint8(img):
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
        lo, hi = _limits(p)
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
    _to_uint8(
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
  frames = [_to_uint8(c) for c in colors]
  stem = Path(stem)
  return [write_animation(stem.with_suffix(f".{f}"), frames, fps) for f in formats]


def write_sweep_gif(path, recon: Reconstruction, ts=None, view=(0, 0), fps: int = 10) -> Path:
  """GIF of an articulation sweep (`write_sweep` with formats=("gif",))."""
  return write_sweep(Path(path).with_suffix(""), recon, ts, view, fps, ("gif",))[0]


def write_orbit_gif(path, recon: Reconstruction, target=0.0, n: int = 24, fps: int = 10) -> Path:
  """GIF of an orbit around the object at articulation `target`."""
  return write_orbit(Path(path).with_suffix(""), recon, target, n, fps, ("gif",))[0]


_PART_COLORS = [
  (230, 25, 75),
  (60, 180, 75),
  (0, 130, 200),
  (245, 130, 48),
  (145, 30, 180),
  (70, 240, 240),
  (240, 50, 230),
  (210, 245, 60),
]


def axis_segment(recon: Reconstruction, part, state: int):
  """3D end points [2,3] of a drawn axis: through the part's centroid (prismatic) or pivot
  line point nearest the part's centroid (revolute), +- half the part's extent."""
  sel = (recon.part == part.index) & (recon.state == state)
  if not sel.any():
    sel = recon.part == part.index
  pts = recon.means[sel]
  c = pts.mean(0)
  a = np.asarray(part.axis, float)
  if joint_info(part.joint_type).has_pivot:
    c = part.pivot + ((c - part.pivot) @ a) * a
  half = max(float(np.ptp(pts @ a)) * 0.6, 0.05)
  return np.stack([c - half * a, c + half * a])


def write_axis_overlays(out_dir, recon: Reconstruction, images) -> list:
  """PNGs `axes_s{s}_v{v}.png`: each input image with the predicted axes drawn on it.

  images: [S,V,H,W,3] in [0,1] (the images the reconstruction was made from).
  """
  from PIL import Image, ImageDraw

  out_dir = Path(out_dir)
  out_dir.mkdir(parents=True, exist_ok=True)
  images = np.asarray(images)
  paths = []
  for s in range(images.shape[0]):
    for v in range(images.shape[1]):
      im = Image.fromarray(_to_uint8(images[s, v]))
      draw = ImageDraw.Draw(im)
      E, K = recon.extrinsics[s, v].astype(float), recon.intrinsics[s, v].astype(float)
      for p in recon.parts:
        seg = axis_segment(recon, p, s)
        pc = seg @ E[:, :3].T + E[:, 3]
        if (pc[:, 2] <= 1e-6).any():
          continue
        # K uses the pixel-centre (+0.5) convention; PIL's integer coordinates are
        # pixel centres, hence the -0.5.
        uv = (pc[:, :2] / pc[:, 2:]) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]] - 0.5
        col = _PART_COLORS[(p.index - 1) % len(_PART_COLORS)]
        draw.line([tuple(uv[0]), tuple(uv[1])], fill=col, width=3)
        draw.text(tuple(uv[1] + 3), f"{p.index}{joint_info(p.joint_type).symbol}", fill=col)
      path = out_dir / f"axes_s{s}_v{v}.png"
      im.save(path)
      paths.append(path)
  return paths


def export_all(
  out_dir,
  recon: Reconstruction,
  images=None,
  files=None,
  rbar=None,
  gifs: bool = True,
  urdf_scale: float = 1.0,
) -> dict:
  """Everything into out_dir: gaussians_state{s}.ply per input state (with part labels),
  reconstruction.npz, joints.json, cameras.json, URDF + meshes, sweep/orbit GIFs and MP4s
  (`gifs`) and axis PNGs (if images given). urdf_scale: URDF length units per normalized
  unit. See EXPORT_OUTPUTS for the names."""
  out_dir = Path(out_dir)
  out_dir.mkdir(parents=True, exist_ok=True)
  written = {}
  for s in range(recon.num_states):
    written[f"ply_state{s}"] = write_ply(
      out_dir / f"gaussians_state{s}.ply", dict(articulate_to(recon, float(s)), part=recon.part)
    )
  written["reconstruction"] = save_reconstruction(out_dir / "reconstruction.npz", recon, rbar)
  written["joints"] = write_joints_json(out_dir / "joints.json", recon, rbar)
  written["cameras"] = write_cameras_json(out_dir / "cameras.json", recon, files)
  written["urdf"] = write_urdf(out_dir / "urdf", recon, scale=urdf_scale)
  if gifs:
    written["sweep"] = write_sweep(out_dir / "sweep", recon)
    written["orbit"] = write_orbit(out_dir / "orbit", recon)
  if images is not None:
    written["axes"] = write_axis_overlays(out_dir / "axes", recon, images)
  return {
    k: (str(v) if isinstance(v, os.PathLike) else [str(x) for x in v]) for k, v in written.items()
  }
