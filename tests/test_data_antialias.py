"""Antialiased (supersampled) ground truth: coverage converges to the analytic one, k = 1 is the
plain renderer, depth / part labels are those of the pixel-centre ray, and the builder's
--supersample keeps the objects, cameras, depth and labels of a plain build."""

import numpy as np
import pytest

from artsplat_jax.data import antialias, build, cameras, render, store
from artsplat_jax.data.assets import load_object
from artsplat_jax.data.procedural import generate_object

# A square in the plane z = 0 seen straight on by a camera at z = -2 (f = 20 px, 16 x 16): its
# image is the axis-aligned rectangle u in [3.3, 11.7], v in [4.6, 12.15] (pixels).
_F, _C, _Z = 20.0, 8.0, 2.0
_U, _V = (3.3, 11.7), (4.6, 12.15)
_COLOR = np.array([0.2, 0.5, 0.8], np.float32)


def _square_scene():
  x = [(u - _C) * _Z / _F for u in _U]
  y = [(v - _C) * _Z / _F for v in _V]
  quad = np.array([[x[0], y[0], 0], [x[1], y[0], 0], [x[1], y[1], 0], [x[0], y[1], 0]])
  tris = quad[[[0, 1, 2], [0, 2, 3]]].astype(np.float32)
  n = np.tile(np.array([0, 0, -1.0], np.float32), (2, 1))
  one = np.ones(2, np.float32)
  return render.RenderScene(
    tris=tris,
    face_part=np.zeros(2, np.int32),
    normals=n,
    face_color=np.tile(_COLOR, (2, 1)),
    face_tex=np.full(2, -1, np.int32),
    face_uv=np.zeros((2, 3, 2), np.float32),
    face_uvb=np.zeros((2, 3, 2), np.float32),
    lam_front=one,
    lam_back=one,
    tex_pool=np.ones((1, 3), np.float32),
    tex_offset=np.zeros(0, np.int64),
    tex_h=np.zeros(0, np.int64),
    tex_w=np.zeros(0, np.int64),
    s=np.zeros(0),
    center=np.zeros(3),
    scale=1.0,
  )


def _square_camera():
  extri = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, _Z]], np.float64)
  K = np.array([[_F, 0, _C], [0, _F, _C], [0, 0, 1]], np.float32)
  return extri, K


def _analytic_coverage(H=16, W=16):
  j = np.arange(W)
  i = np.arange(H)
  cu = np.clip(np.minimum(j + 1, _U[1]) - np.maximum(j, _U[0]), 0, 1)
  cv = np.clip(np.minimum(i + 1, _V[1]) - np.maximum(i, _V[0]), 0, 1)
  return cv[:, None] * cu[None, :]


def test_supersampled_square_converges_to_its_analytic_coverage():
  scene = _square_scene()
  extri, K = _square_camera()
  exact = _analytic_coverage()
  errs = []
  for k in (1, 3, 5, 9, 15):
    out = antialias.render_frame_aa(scene, None, extri, K, 16, 16, k)
    err = np.abs(out["coverage"] - exact)
    # each pixel's coverage is a k x k point count: off by < 1/k per edge it straddles
    assert err.max() <= 2.0 / k + 1e-6, (k, err.max())
    # colour = the square's colour composited on white with that coverage (a box filter)
    expect = out["coverage"][..., None] * _COLOR + (1 - out["coverage"][..., None])
    np.testing.assert_allclose(out["rgb"], expect, atol=1e-6)
    errs.append(np.abs(out["coverage"] - exact).sum())
  assert all(b < a for a, b in zip(errs, errs[1:])), errs
  assert errs[-1] < 0.15 * errs[0], errs
  # interior / exterior pixels are exact at any k
  out = antialias.render_frame_aa(scene, None, extri, K, 16, 16, 3)
  assert np.all(out["coverage"][exact == 1] == 1) and np.all(out["coverage"][exact == 0] == 0)


def _proc_scene(tmp_path):
  obj = load_object(generate_object("cabinet", 3, tmp_path / "cab"))
  c, sc = render.normalization(obj)
  scene = render.build_scene(obj, np.full(len(obj.joints), 0.7), c, sc)
  e, a = np.array([20.0, 55.0]), np.array([30.0, 200.0])
  ext = cameras.look_at(e, a, 2.6)
  K = cameras.intrinsics(28, 28, 50.0)  # float32, as the builder's
  return scene, ext, K


def test_k1_is_render_frame_and_odd_k_keeps_centre_ray_depth_and_labels(tmp_path):
  scene, ext, K = _proc_scene(tmp_path)
  for e in ext:
    ref = render.render_frame(scene, None, e, K, 28, 28)
    one = antialias.render_frame_aa(scene, None, e, K, 28, 28, 1)
    for key in ("rgb", "depth", "part"):
      np.testing.assert_array_equal(one[key], ref[key])
    np.testing.assert_array_equal(one["coverage"], (ref["part"] >= 0).astype(np.float32))
    for k in (2, 3, 5):
      aa = antialias.render_frame_aa(scene, None, e, K, 28, 28, k)
      np.testing.assert_array_equal(aa["depth"], ref["depth"])  # bit-identical
      np.testing.assert_array_equal(aa["part"], ref["part"])
      # supersampling changes colours only near edges (silhouettes, texture, creases)
      assert not np.array_equal(aa["rgb"], ref["rgb"])
      inner = aa["coverage"] == 1
      assert np.all(aa["part"][aa["coverage"] == 0] == -1)
      assert np.all(aa["part"][inner] >= 0)
      assert np.all(aa["rgb"][aa["coverage"] == 0] == 1.0)
  views = antialias.raycast_views_aa(scene, None, ext, K, 28, 28, 3)
  assert views["rgb"].shape == (2, 28, 28, 3) and views["coverage"].shape == (2, 28, 28)


def test_bad_factor(tmp_path):
  scene = _square_scene()
  extri, K = _square_camera()
  for k in (0, -1, 1.5):
    with pytest.raises(ValueError):
      antialias.render_frame_aa(scene, None, extri, K, 16, 16, k)


def test_builder_supersample_keeps_objects_cameras_depth_and_labels(tmp_path):
  common = [
    "--size",
    "28",
    "--states",
    "2",
    "--views",
    "2",
    "--workers",
    "1",
    "--seed",
    "3",
    "--no-progress",
  ]
  assert build.main(["--out", str(tmp_path / "plain"), "--train", "2", "--test", "2"] + common) == 0
  # only the test split, supersampled: the same objects as the test split of the full list
  assert (
    build.main(
      [
        "--out",
        str(tmp_path / "aa"),
        "--train",
        "2",
        "--test",
        "2",
        "--splits",
        "test",
        "--supersample",
        "3",
      ]
      + common
    )
    == 0
  )
  mp, ma = store.read_manifest(tmp_path / "plain"), store.read_manifest(tmp_path / "aa")
  assert ma["splits"]["test"] == mp["splits"]["test"] and len(ma["splits"]["test"]) == 2
  assert ma["splits"]["train"] == [] and ma["config"]["supersample"] == 3
  differ = 0
  for name in mp["splits"]["test"]:
    rp, ra = store.ObjectRecord(tmp_path / "plain", name), store.ObjectRecord(tmp_path / "aa", name)
    assert ra.meta["supersample"] == 3 and rp.meta["supersample"] == 1
    np.testing.assert_array_equal(ra.extrinsics, rp.extrinsics)
    np.testing.assert_array_equal(ra.intrinsics, rp.intrinsics)
    assert ra.meta["states"] == rp.meta["states"]
    for s in range(rp.num_states):
      for v in range(rp.num_views):
        fp, fa = rp.read_frame(s, v), ra.read_frame(s, v)
        np.testing.assert_array_equal(fa["depth"], fp["depth"])
        np.testing.assert_array_equal(fa["part"], fp["part"])
        differ += int(not np.array_equal(fa["rgb"], fp["rgb"]))
  assert differ > 0
