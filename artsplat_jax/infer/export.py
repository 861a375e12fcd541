"""Exports of a Reconstruction: 3DGS PLY, joints.json, cameras.json, URDF (+ meshes), GIF sweeps
and orbits, axis-overlay PNGs.

Frames and units: everything is in the canonical frame of the first input camera (OpenCV axes:
x right, y down, z forward; world-to-camera extrinsics), lengths in normalized units (divided by
r̄, the mean distance of the foreground from that camera), angles in radians.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from plyfile import PlyData, PlyElement

from artsplat_jax.infer.articulate import articulate_to
from artsplat_jax.infer.reconstruction import Reconstruction
from artsplat_jax.infer.reconstruction_file import save_reconstruction

__all__ = [
    "write_ply", "read_ply", "joints_dict", "write_joints_json", "cameras_dict",
    "write_cameras_json", "part_meshes", "write_urdf", "write_sweep_gif", "write_orbit_gif",
    "write_axis_overlays", "orbit_cameras", "export_all",
]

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
    full[:, :min(k, sh.shape[1])] = sh[:, :k]
    quats = np.asarray(gaussians["quats"], np.float64).reshape(n, 4)
    quats = quats / np.maximum(np.linalg.norm(quats, axis=-1, keepdims=True), 1e-12)
    scales = np.asarray(gaussians["scales"], np.float64).reshape(n, 3)
    names = (["x", "y", "z", "nx", "ny", "nz"] + [f"f_dc_{i}" for i in range(3)]
             + [f"f_rest_{i}" for i in range(3 * (k - 1))] + ["opacity"]
             + [f"scale_{i}" for i in range(3)] + [f"rot_{i}" for i in range(4)])
    cols = [means, np.zeros((n, 3)), full[:, 0, :],
            full[:, 1:, :].transpose(0, 2, 1).reshape(n, -1),
            _logit(gaussians["opacities"]).reshape(n, 1),
            np.log(np.maximum(scales, 1e-12)), quats]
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
    out = dict(means=np.stack([col("x"), col("y"), col("z")], -1), quats=quats,
               scales=np.exp(np.stack([col(f"scale_{i}") for i in range(3)], -1)),
               opacities=1.0 / (1.0 + np.exp(-col("opacity"))), sh=sh)
    if "part" in names:
        out["part"] = np.rint(col("part")).astype(np.int32)
    return out


# ----------------------------------------------------------------------------- JSON
_FRAME = ("canonical: OpenCV camera frame of input image 0 (state 0, view 0), x right, y down, "
          "z forward; lengths in normalized units (object units / rbar)")


def _floats(a):
    return [float(x) if np.isfinite(x) else None for x in np.asarray(a, np.float64).reshape(-1)]


def joints_dict(recon: Reconstruction, rbar: float | None = None) -> dict:
    """The joints.json content (see docs/formats.md)."""
    parts = []
    for p in recon.parts:
        parts.append(dict(
            index=p.index, type=p.type_name, axis=_floats(p.axis),
            pivot=_floats(p.pivot) if p.joint_type == 1 else None,
            values=_floats(p.values), value_unit="rad" if p.joint_type == 1 else "normalized",
            num_gaussians=p.support, confidence=float(p.confidence), warning=p.warning,
            diagnostics={k: (float(v) if isinstance(v, (int, float, np.floating)) else v)
                         for k, v in p.diagnostics.items()}))
    return dict(format="artsplat-joints/1", frame=_FRAME, num_states=recon.num_states,
                rbar=None if rbar is None else float(rbar), static=not recon.parts,
                message=recon.message, parts=parts)


def write_joints_json(path, recon: Reconstruction, rbar: float | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(joints_dict(recon, rbar), indent=2))
    return path


def cameras_dict(recon: Reconstruction, files=None) -> dict:
    """The cameras.json content: per input image world-to-camera 4x4 and intrinsics (pixels)."""
    s_, v_ = recon.extrinsics.shape[:2]
    cams = []
    for s in range(s_):
        for v in range(v_):
            w2c = np.eye(4)
            w2c[:3] = recon.extrinsics[s, v]
            cams.append(dict(state=s, view=v,
                             file=None if files is None else str(files[s][v]),
                             world_to_camera=w2c.tolist(),
                             intrinsics=np.asarray(recon.intrinsics[s, v], float).tolist(),
                             width=recon.width, height=recon.height))
    return dict(format="artsplat-cameras/1", frame=_FRAME,
                pixel_convention="pixel (row i, col j) has its centre at (j + 0.5, i + 0.5)",
                image_size=[recon.height, recon.width], cameras=cams)


def write_cameras_json(path, recon: Reconstruction, files=None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(cameras_dict(recon, files), indent=2))
    return path


# ----------------------------------------------------------------------------- URDF
def closed_target(recon: Reconstruction) -> dict:
    """Target with every part at value 0 (the closed configuration, URDF q = 0)."""
    return {p.index: 0.0 for p in recon.parts}


def part_meshes(recon: Reconstruction, target=None, mesher=None) -> list:
    """One trimesh per link (index 0 = base, k = part k) of the Gaussians at `target`
    (default: closed). `mesher(means, scales, opacities) -> Trimesh` defaults to
    `eval.meshing.density_mesh`."""
    from artsplat_jax.eval.meshing import density_mesh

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


def write_urdf(out_dir, recon: Reconstruction, name: str = "artsplat_object",
               meshes=None) -> Path:
    """Write `<name>.urdf` plus `meshes/link_k.obj` into out_dir.

    Links: `base` (static part, index 0) and `link_k` per part. Joint `joint_k` (revolute or
    prismatic) has origin = pivot (revolute; 0 for prismatic), axis = part axis, limits covering
    [min(0, observed), max(observed)], and joint position q = the absolute theta (rad) / d
    (normalized units) of the paper's joint map, so q = 0 is the closed configuration. Each
    child's mesh is the part at q = 0 expressed in its link frame (visual origin = -pivot), so
    at q = 0 everything sits where the reconstruction is. A <mujoco> block lets MuJoCo's URDF
    importer find the meshes.
    """
    out_dir = Path(out_dir)
    (out_dir / "meshes").mkdir(parents=True, exist_ok=True)
    meshes = part_meshes(recon) if meshes is None else meshes
    files = []
    for k, mesh in enumerate(meshes):
        fn = f"meshes/link_{k}.obj"
        if len(mesh.faces) == 0:  # keep the link loadable: a tiny tetrahedron at its centroid
            import trimesh
            sel = recon.part == k
            c = recon.means[sel].mean(0) if sel.any() else np.zeros(3)
            mesh = trimesh.creation.icosphere(subdivisions=0, radius=1e-3)
            mesh.apply_translation(c)
        mesh.export(out_dir / fn)
        files.append(fn)

    def link(lname, mesh_file, offset):
        o = " ".join(f"{x:.9g}" for x in offset)
        geo = f'<geometry><mesh filename={quoteattr(mesh_file)}/></geometry>'
        return (f'  <link name="{lname}">\n'
                f'    <inertial><origin xyz="0 0 0"/><mass value="1.0"/>'
                f'<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>\n'
                f'    <visual><origin xyz="{o}" rpy="0 0 0"/>{geo}</visual>\n'
                f'    <collision><origin xyz="{o}" rpy="0 0 0"/>{geo}</collision>\n'
                f'  </link>\n')

    xml = [f'<?xml version="1.0"?>\n<robot name="{name}">\n',
           '  <mujoco><compiler meshdir="." strippath="false" discardvisual="false" '
           'balanceinertia="true"/></mujoco>\n',
           link("base", files[0], (0, 0, 0))]
    for p in recon.parts:
        pivot = np.asarray(p.pivot, float) if p.joint_type == 1 else np.zeros(3)
        xml.append(link(f"link_{p.index}", files[p.index], -pivot))
        lo, hi = _limits(p)
        jt = "revolute" if p.joint_type == 1 else "prismatic"
        xml.append(
            f'  <joint name="joint_{p.index}" type="{jt}">\n'
            f'    <parent link="base"/><child link="link_{p.index}"/>\n'
            f'    <origin xyz="{" ".join(f"{x:.9g}" for x in pivot)}" rpy="0 0 0"/>\n'
            f'    <axis xyz="{" ".join(f"{x:.9g}" for x in p.axis)}"/>\n'
            f'    <limit lower="{lo:.9g}" upper="{hi:.9g}" effort="10" velocity="1"/>\n'
            f'  </joint>\n')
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


def write_sweep_gif(path, recon: Reconstruction, ts=None, view=(0, 0), fps: int = 10) -> Path:
    """GIF of an articulation sweep t in `ts` (default -0.25..1.25) seen from input camera
    `view` = (state, view)."""
    import imageio.v2 as imageio

    from artsplat_jax.infer.rendering import render_state

    ts = np.linspace(-0.25, 1.25, 16) if ts is None else ts
    s, v = view
    frames = [_to_uint8(render_state(recon, float(t), recon.extrinsics[s, v][None],
                                     recon.intrinsics[s, v][None])["color"][0]) for t in ts]
    frames += frames[-2:0:-1]  # ping-pong without repeating the end frames
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(str(path), frames, duration=1.0 / fps, loop=0)
    return path


def write_orbit_gif(path, recon: Reconstruction, target=0.0, n: int = 24, fps: int = 10) -> Path:
    """GIF of an orbit around the object at articulation `target`."""
    import imageio.v2 as imageio

    from artsplat_jax.infer.rendering import render_state

    exts, Ks = orbit_cameras(recon, n)
    colors = render_state(recon, target, exts, Ks)["color"]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(str(path), [_to_uint8(c) for c in colors], duration=1.0 / fps, loop=0)
    return path


_PART_COLORS = [(230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180),
                (70, 240, 240), (240, 50, 230), (210, 245, 60)]


def axis_segment(recon: Reconstruction, part, state: int):
    """3D end points [2,3] of a drawn axis: through the part's centroid (prismatic) or pivot
    line point nearest the part's centroid (revolute), +- half the part's extent."""
    sel = (recon.part == part.index) & (recon.state == state)
    if not sel.any():
        sel = recon.part == part.index
    pts = recon.means[sel]
    c = pts.mean(0)
    a = np.asarray(part.axis, float)
    if part.joint_type == 1:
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
                draw.text(tuple(uv[1] + 3), f"{p.index}{'R' if p.joint_type == 1 else 'P'}",
                          fill=col)
            path = out_dir / f"axes_s{s}_v{v}.png"
            im.save(path)
            paths.append(path)
    return paths


def export_all(out_dir, recon: Reconstruction, images=None, files=None, rbar=None,
               gifs: bool = True) -> dict:
    """Everything into out_dir: gaussians_state{s}.ply per input state (with part labels),
    reconstruction.npz, joints.json, cameras.json, URDF + meshes, sweep/orbit GIFs and axis
    PNGs (if images given)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = {}
    for s in range(recon.num_states):
        written[f"ply_state{s}"] = write_ply(out_dir / f"gaussians_state{s}.ply",
                                             dict(articulate_to(recon, float(s)),
                                                  part=recon.part))
    written["reconstruction"] = save_reconstruction(out_dir / "reconstruction.npz", recon, rbar)
    written["joints"] = write_joints_json(out_dir / "joints.json", recon, rbar)
    written["cameras"] = write_cameras_json(out_dir / "cameras.json", recon, files)
    written["urdf"] = write_urdf(out_dir / "urdf", recon)
    if gifs:
        written["sweep"] = write_sweep_gif(out_dir / "sweep.gif", recon)
        written["orbit"] = write_orbit_gif(out_dir / "orbit.gif", recon)
    if images is not None:
        written["axes"] = write_axis_overlays(out_dir / "axes", recon, images)
    return {k: (str(v) if isinstance(v, os.PathLike) else [str(x) for x in v])
            for k, v in written.items()}
