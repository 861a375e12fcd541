"""Loader tests: the real PartNet-Mobility object 3763 and hand-made broken folders."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yourdfpy

from artsplat_jax.data.assets import AssetError, load_object
from artsplat_jax.geometry import JointType

FIX = Path(__file__).parent / "fixtures" / "partnet_mobility" / "3763"


def _urdf_fk_lid(q_slide, q_rot):
  """Lid vertices in the base frame straight from yourdfpy + the OBJ file (independent path)."""
  u = yourdfpy.URDF.load(str(FIX / "mobility.urdf"), load_meshes=False)
  u.update_cfg({"joint_2": q_slide, "joint_0": q_rot})
  T = u.get_transform("link_0", "base")
  vis = [l for l in u.robot.links if l.name == "link_0"][0].visuals[0]
  m = trimesh.load(str(FIX / vis.geometry.mesh.filename), process=False)
  v = np.asarray(m.vertices) @ vis.origin[:3, :3].T + vis.origin[:3, 3]
  return v @ T[:3, :3].T + T[:3, 3]


def test_3763_loads_and_only_lid_moves_by_urdf_motion():
  obj = load_object(FIX)
  assert len(obj.joints) == 1 and obj.num_parts == 2
  j = obj.joints[0]
  assert j.type == JointType.PRISMATIC and j.child_link == "link_0_helper"
  np.testing.assert_allclose(j.axis, [0, 0, 1], atol=1e-9)  # mesh +y = base +z
  assert (j.lower, j.upper) == pytest.approx((-0.108, -0.008))
  assert obj.locked == {"joint_0": 0.0}
  sa, sb = np.array([0.2]), np.array([0.9])
  ma, mb = obj.meshes_at(sa), obj.meshes_at(sb)
  # static base identical; lid moves by exactly (sb - sa) * range along the axis
  np.testing.assert_array_equal(ma[0].vertices, mb[0].vertices)
  d = mb[1].vertices - ma[1].vertices
  np.testing.assert_allclose(d, np.broadcast_to((0.9 - 0.2) * 0.1 * j.axis, d.shape), atol=1e-12)
  # and the lid is where yourdfpy's own FK puts the OBJ's vertices
  lid = _urdf_fk_lid(j.position(0.9), 0.0)
  got = mb[1].vertices
  # trimesh may split vertices differently: compare as point sets
  dist = np.min(np.linalg.norm(got[:, None] - lid[None], axis=-1), axis=1)
  assert dist.max() < 1e-9
  np.testing.assert_allclose(obj.joint_values(sb), [0.9 * 0.1])


def test_3763_slider_plus_modes():
  rev = load_object(FIX, slider_plus="revolute", continuous_range=(-1.0, 2.0))
  j = rev.joints[0]
  assert (
    j.type == JointType.REVOLUTE and (j.lower, j.upper) == (-1.0, 2.0) and j.child_link == "link_0"
  )
  assert rev.locked == {"joint_2": pytest.approx(-0.108)}
  a, b = rev.meshes_at([0.0]), rev.meshes_at([1.0])
  np.testing.assert_array_equal(a[0].vertices, b[0].vertices)
  # rotation about the bottle axis keeps every lid vertex's height and distance to the axis
  np.testing.assert_allclose(a[1].vertices[:, 2], b[1].vertices[:, 2], atol=1e-12)
  assert np.abs(a[1].vertices - b[1].vertices).max() > 1e-3
  with pytest.raises(AssetError, match="slider\\+"):
    load_object(FIX, slider_plus="reject")


def _copy(tmp_path):
  dst = tmp_path / "obj"
  shutil.copytree(FIX, dst)
  for p in dst.rglob("*"):
    p.chmod(0o644 if p.is_file() else 0o755)
  return dst


def test_missing_mesh_names_object_and_file(tmp_path):
  d = _copy(tmp_path)
  (d / "textured_objs" / "original-3.obj").unlink()
  with pytest.raises(
    AssetError, match=r"object obj: missing mesh file 'textured_objs/original-3.obj'"
  ):
    load_object(d)


def test_bad_xml(tmp_path):
  d = _copy(tmp_path)
  (d / "mobility.urdf").write_text("<robot name='x'><link name='base'>")
  with pytest.raises(AssetError, match="object obj: cannot parse .*mobility.urdf"):
    load_object(d)


def test_escaping_path(tmp_path):
  d = _copy(tmp_path)
  (tmp_path / "evil.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
  u = (d / "mobility.urdf").read_text().replace("textured_objs/original-3.obj", "../evil.obj")
  (d / "mobility.urdf").write_text(u)
  with pytest.raises(AssetError, match="leaves the object folder"):
    load_object(d)


def test_chain_rejected(tmp_path):
  d = _copy(tmp_path)
  # hang a revolute child link off the moving lid: a chain
  extra = """	<link name="link_9"><visual name="cap-9"><origin xyz="0 0 0"/><geometry>
		<mesh filename="textured_objs/original-2.obj"/></geometry></visual></link>
	<joint name="joint_9" type="revolute"><origin xyz="0 0 0"/><axis xyz="1 0 0"/>
		<child link="link_9"/><parent link="link_0"/><limit lower="0" upper="1"/></joint>
</robot>"""
  u = (d / "mobility.urdf").read_text().replace("</robot>", extra)
  (d / "mobility.urdf").write_text(u)
  with pytest.raises(AssetError, match="chain"):
    load_object(d)


def test_fixed_child_of_moving_link_joins_its_part(tmp_path):
  d = _copy(tmp_path)
  extra = """	<link name="link_9"><visual name="cap-9"><origin xyz="0 0 0"/><geometry>
		<mesh filename="textured_objs/original-2.obj"/></geometry></visual></link>
	<joint name="joint_9" type="fixed"><origin xyz="0 0 0.5"/>
		<child link="link_9"/><parent link="link_0"/></joint>
</robot>"""
  (d / "mobility.urdf").write_text((d / "mobility.urdf").read_text().replace("</robot>", extra))
  obj = load_object(d)
  assert "link_9" in obj.part_links[1]
  a, b = obj.meshes_at([0.0]), obj.meshes_at([1.0])
  np.testing.assert_allclose(
    b[1].vertices - a[1].vertices, np.broadcast_to([0, 0, 0.1], a[1].vertices.shape), atol=1e-12
  )


def test_bad_joint_values():
  obj = load_object(FIX, load_meshes=False)
  with pytest.raises(ValueError, match="expected 1 joint values"):
    obj.joint_values([0.1, 0.2])
  with pytest.raises(ValueError, match="non-finite"):
    obj.cfg([np.nan])
