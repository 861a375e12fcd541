"""Exports: PLY layout + round trip through our rasterizer, joints/cameras JSON, overlays, GIFs."""

import json

import numpy as np
import pytest
from helpers.infer import synthetic_preds
from plyfile import PlyData

from artsplat_jax.geometry import GAUSSIAN_FIELDS
from artsplat_jax.infer import export
from artsplat_jax.infer.articulate_recon import articulate_to
from artsplat_jax.infer.reconstruction import PostConfig, postprocess
from artsplat_jax.infer.rendering import render_gaussians


@pytest.fixture(scope="module")
def recon():
  rec = postprocess(synthetic_preds(n_per_part=400), PostConfig(voxel_size=None))
  rng = np.random.default_rng(0)
  # Non-trivial rotations / scales / higher SH so the round trip exercises every field.
  q = rng.normal(size=(rec.num_gaussians, 4)).astype(np.float32)
  rec.quats = q / np.linalg.norm(q, axis=1, keepdims=True)
  rec.scales = rng.uniform(0.005, 0.02, (rec.num_gaussians, 3)).astype(np.float32)
  sh = np.zeros((rec.num_gaussians, 25, 3), np.float32)
  sh[:, 0] = rec.sh[:, 0]
  sh[:, 1:16] = 0.05 * rng.normal(size=(rec.num_gaussians, 15, 3))
  rec.sh = sh
  return rec


def test_ply_has_inria_layout(recon, tmp_path):
  g = articulate_to(recon, 0.0)
  path = export.write_ply(tmp_path / "g.ply", g)
  v = PlyData.read(str(path))["vertex"]
  names = [p.name for p in v.properties]
  assert names[:9] == ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
  assert names[9:54] == [f"f_rest_{i}" for i in range(45)]
  assert names[54:] == [
    "opacity",
    "scale_0",
    "scale_1",
    "scale_2",
    "rot_0",
    "rot_1",
    "rot_2",
    "rot_3",
  ]
  assert export.read_ply(path).part is None
  i = 7
  np.testing.assert_allclose(
    v["opacity"][i], np.log(g.opacities[i] / (1 - g.opacities[i])), rtol=1e-4
  )
  np.testing.assert_allclose(v["scale_1"][i], np.log(g.scales[i, 1]), rtol=1e-5)
  np.testing.assert_allclose(v["rot_0"][i], g.quats[i, 0], atol=1e-6)  # w first
  np.testing.assert_allclose(v["f_rest_16"][i], g.sh[i, 2, 1], atol=1e-7)  # channel-major


def test_ply_round_trip_renders_the_same_image(recon, tmp_path):
  g = articulate_to(recon, 1.0)
  g = g.replace(sh=g.sh[:, :16])  # the PLY keeps degree 3
  back = export.read_ply(export.write_ply(tmp_path / "g.ply", g))
  for k in GAUSSIAN_FIELDS:
    np.testing.assert_allclose(getattr(back, k), getattr(g, k), rtol=1e-5, atol=1e-6, err_msg=k)
  ext = np.array([np.eye(3, 4), np.eye(3, 4)], np.float32)
  ext[1, 0, 3] = 0.1
  K = np.tile(np.array([[100, 0, 32], [0, 100, 32], [0, 0, 1]], np.float32), (2, 1, 1))
  a = render_gaussians(g, ext, K, 64, 64)
  b = render_gaussians(back, ext, K, 64, 64)
  assert a["alpha"].mean() > 0.05  # the object is actually in view
  np.testing.assert_allclose(b["color"], a["color"], atol=1e-4)


def test_joints_and_cameras_json(recon, tmp_path):
  jpath = export.write_joints_json(tmp_path / "joints.json", recon, rbar=2.5)
  j = json.loads(jpath.read_text())
  assert j["num_states"] == 2 and not j["static"] and j["rbar"] == 2.5
  types = sorted(p["type"] for p in j["parts"])
  assert types == ["prismatic", "revolute"]
  rev = next(p for p in j["parts"] if p["type"] == "revolute")
  assert np.isclose(np.linalg.norm(rev["axis"]), 1.0) and len(rev["values"]) == 2
  assert rev["value_unit"] == "rad" and len(rev["pivot"]) == 3
  pri = next(p for p in j["parts"] if p["type"] == "prismatic")
  assert pri["pivot"] is None
  c = json.loads(export.write_cameras_json(tmp_path / "cameras.json", recon).read_text())
  assert len(c["cameras"]) == recon.extrinsics.shape[0] * recon.extrinsics.shape[1]
  cam = c["cameras"][1]
  np.testing.assert_allclose(
    np.asarray(cam["world_to_camera"])[:3], recon.extrinsics[cam["state"], cam["view"]], atol=1e-6
  )
  assert np.asarray(cam["intrinsics"]).shape == (3, 3)


def test_axis_overlay_draws_on_the_image(recon, tmp_path):
  from PIL import Image

  s_, v_ = recon.extrinsics.shape[:2]
  images = np.ones((s_, v_, 64, 64, 3), np.float32)
  paths = export.write_axis_overlays(tmp_path, recon, images)
  assert len(paths) == s_ * v_
  im = np.asarray(Image.open(paths[0]))
  assert im.shape == (64, 64, 3)
  assert (im < 250).any(axis=-1).sum() > 20  # coloured axis pixels on the white image


def test_sweep_and_orbit_gifs(recon, tmp_path):
  import imageio.v3 as iio

  recon.height = recon.width = 64
  p = export.write_sweep_gif(tmp_path / "sweep.gif", recon, ts=[0.0, 1.0])
  frames = iio.imread(p, index=None)
  assert frames.shape[0] == 2 and frames.shape[1:3] == (64, 64)
  assert np.abs(frames[0].astype(int) - frames[1].astype(int)).sum() > 0  # the door moved
  p = export.write_orbit_gif(tmp_path / "orbit.gif", recon, n=2)
  assert iio.imread(p, index=None).shape[0] == 2


def test_orbit_cameras_look_at_the_object_upright(recon):
  exts, Ks = export.orbit_cameras(recon, n=4, elevation_deg=0.0)
  centre = np.median(recon.means, 0)
  up = -recon.extrinsics[0, 0, 1, :3]  # camera 0's up in the world (OpenCV y is down)
  for e in exts:
    assert np.isclose(np.linalg.det(e[:, :3]), 1.0, atol=1e-5)
    pc = e[:, :3] @ centre + e[:, 3]
    np.testing.assert_allclose(pc[:2], 0.0, atol=1e-5)  # centre on the optical axis
    assert pc[2] > 0
    np.testing.assert_allclose(-e[1, :3], up, atol=1e-5)  # same up as camera 0, no roll


def test_ply_carries_part_labels_after_the_inria_fields(recon, tmp_path):
  g = articulate_to(recon, 0.0).replace(part=recon.part)
  path = export.write_ply(tmp_path / "g.ply", g)
  v = PlyData.read(str(path))["vertex"]
  names = [p.name for p in v.properties]
  assert names[:62] == [
    p.name
    for p in PlyData.read(str(export.write_ply(tmp_path / "plain.ply", articulate_to(recon, 0.0))))[
      "vertex"
    ].properties
  ]
  assert names[62:] == ["part"] and v["part"].dtype == np.float32
  back = export.read_ply(path)
  np.testing.assert_array_equal(back.part, recon.part)
  assert set(np.unique(back.part)) == {0, 1, 2}
