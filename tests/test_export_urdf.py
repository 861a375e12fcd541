"""The URDF loads in yourdfpy and MuJoCo, and moving a joint moves its part by the estimated
motion (the articulation transform of the reconstruction)."""

import numpy as np
import pytest
import trimesh
from helpers.infer import synthetic_preds

from artsplat_jax.infer import export
from artsplat_jax.infer.articulate_recon import articulate_to
from artsplat_jax.infer.reconstruction import PostConfig, postprocess


@pytest.fixture(scope="module")
def urdf(tmp_path_factory):
  rec = postprocess(synthetic_preds(n_per_part=2000), PostConfig(voxel_size=None))
  out = tmp_path_factory.mktemp("urdf")
  meshes = export.part_meshes(rec)
  return rec, meshes, export.write_urdf(out, rec, meshes=meshes), out


def _expected_world_vertices(rec, part, q, closed_mesh):
  """Closed-state mesh vertices moved by the reconstruction's own articulation transform."""
  v = np.asarray(closed_mesh.vertices, np.float32)
  n = v.shape[0]
  fake = dict(means=v, quats=np.tile([1.0, 0, 0, 0], (n, 1)).astype(np.float32))
  # Reuse articulate_to on a copy whose Gaussians are the mesh vertices, all of this part and
  # born in state 0; target = q absolute, start = closed (values 0) -> delta = q.
  import copy

  r = copy.copy(rec)
  r.parts = [copy.copy(p) for p in rec.parts]
  for p in r.parts:
    p.values = np.zeros_like(p.values)
  r.means, r.quats = fake["means"], fake["quats"]
  r.scales = np.zeros((n, 3), np.float32)
  r.opacities = np.zeros(n, np.float32)
  r.sh = np.zeros((n, 1, 3), np.float32)
  r.state = np.zeros(n, np.int32)
  r.part = np.full(n, part.index, np.int32)
  return articulate_to(r, {part.index: q}).means


def test_meshes_cover_the_parts(urdf):
  rec, meshes, _, _ = urdf
  closed = articulate_to(rec, export.closed_target(rec)).means
  for k, mesh in enumerate(meshes):
    assert len(mesh.faces) > 0
    pts = closed[rec.part == k]
    d = trimesh.proximity.closest_point(mesh, pts[::10])[1]
    assert np.median(d) < 0.03


def _to_canonical(path, pts):
  C = export.read_urdf_frame(path)["canonical_from_urdf"]
  return np.asarray(pts, np.float64) @ C[:3, :3].T + C[:3, 3]


def _set_distance(a, b):
  """Largest distance from a point of b to its nearest point of a (a, b [n, 3])."""
  return float(np.linalg.norm(a[:, None] - b[None], axis=-1).min(0).max())


def test_yourdfpy_moves_each_part_by_the_estimated_motion(urdf):
  import yourdfpy

  rec, meshes, path, out = urdf
  robot = yourdfpy.URDF.load(str(path), mesh_dir=str(out))
  assert sorted(robot.actuated_joint_names) == [f"joint_{p.index}" for p in rec.parts]
  for p in rec.parts:
    q = float(p.values[1])
    robot.update_cfg({f"joint_{p.index}": q})
    T = robot.get_transform(f"link_{p.index}", "base")
    vis = robot.link_map[f"link_{p.index}"].visuals[0]
    local = trimesh.load(out / vis.geometry.mesh.filename, force="mesh", process=False)
    local = trimesh.transformations.transform_points(local.vertices, vis.origin)
    got = _to_canonical(path, trimesh.transformations.transform_points(local, T))
    exp = _expected_world_vertices(rec, p, q, meshes[p.index])
    assert _set_distance(got, exp[::3]) < 1e-4 and _set_distance(exp, got[::3]) < 1e-4
    # ...and the moved mesh sits on the part's Gaussians observed in state B.
    obs = rec.means[(rec.part == p.index) & (rec.state == 1)]
    moved = trimesh.Trimesh(exp, meshes[p.index].faces, process=False)
    assert np.median(trimesh.proximity.closest_point(moved, obs[::10])[1]) < 0.03
    robot.update_cfg({f"joint_{p.index}": 0.0})


def test_mujoco_loads_and_joints_move_parts(urdf):
  import mujoco

  rec, meshes, path, _ = urdf
  model = mujoco.MjModel.from_xml_path(str(path))
  data = mujoco.MjData(model)
  assert model.njnt == len(rec.parts)
  for p in rec.parts:
    j = model.joint(f"joint_{p.index}")
    assert j.type[0] == (
      mujoco.mjtJoint.mjJNT_HINGE if p.joint_type == 1 else mujoco.mjtJoint.mjJNT_SLIDE
    )
    q = float(p.values[1])
    data.qpos[:] = 0
    data.qpos[model.jnt_qposadr[j.id]] = q
    mujoco.mj_kinematics(model, data)
    body = model.body(f"link_{p.index}").id
    # the visual geom (MuJoCo's URDF import lists a link's collision geoms, then visuals)
    geom = [
      g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom_contype[g] == 0
    ][0]
    mid = model.geom_dataid[geom]
    adr, nv = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
    local = model.mesh_vert[adr : adr + nv].astype(np.float64)
    world = local @ data.geom_xmat[geom].reshape(3, 3).T + data.geom_xpos[geom]
    world = _to_canonical(path, world)
    exp = _expected_world_vertices(rec, p, q, meshes[p.index])
    # MuJoCo re-centres and may deduplicate vertices: compare as point sets.
    assert _set_distance(world, exp[::4]) < 1e-3


def test_static_reconstruction_exports_a_base_only_urdf(tmp_path):
  import json

  import mujoco
  import yourdfpy

  preds = synthetic_preds(n_per_part=600, with_drawer=False)
  preds["joint_map"][..., :3] = [1.0, 0.0, 0.0]
  rec = postprocess(preds, PostConfig(voxel_size=None))
  written = export.export_all(tmp_path, rec, gifs=False)
  j = json.loads(open(written["joints"]).read())
  assert j["static"] and j["parts"] == [] and "static" in j["message"]
  robot = yourdfpy.URDF.load(written["urdf"], mesh_dir=str(tmp_path / "urdf"))
  assert robot.actuated_joint_names == []
  assert mujoco.MjModel.from_xml_path(written["urdf"]).njnt == 0
