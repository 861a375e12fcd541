"""Ground-truth renderer: depth lies on the mesh, labels match the hit triangle's part."""

from pathlib import Path

import numpy as np
import pytest
import trimesh

from artsplat_jax.data import cameras, render
from artsplat_jax.data.assets import load_object
from artsplat_jax.data.example import world_points
from artsplat_jax.data.procedural import generate_object

FIX = Path(__file__).parent / "fixtures" / "partnet_mobility" / "3763"


def _objects(tmp_path):
  yield load_object(FIX)
  for cat, seed in (("cabinet", 0), ("faucet", 2), ("refrigerator", 1)):
    yield load_object(generate_object(cat, seed, tmp_path / cat))


def _camera(scene, rng, n=3, fov=45.0):
  r = np.linalg.norm(scene.tris.reshape(-1, 3), axis=-1).max()
  ex, _, _ = cameras.training_cameras(rng, cameras.camera_distance(r, fov))
  return ex[rng.choice(len(ex), n, replace=False)]


def test_depth_on_mesh_and_labels_match_hit_part(tmp_path):
  rng = np.random.default_rng(0)
  H = W = 40
  K = cameras.intrinsics(H, W, 45.0)
  for obj in _objects(tmp_path):
    s = rng.random(len(obj.joints))
    scene = render.build_scene(obj, s)
    parts = []
    for k in range(obj.num_parts):
      m = scene.face_part == k
      parts.append(trimesh.Trimesh(scene.tris[m].reshape(-1, 3).astype(np.float64),
                                   np.arange(3 * m.sum()).reshape(-1, 3), process=False))
    for ex in _camera(scene, rng):
      out = render.render_frame(scene, None, ex, K, H, W)
      assert out["rgb"].shape == (H, W, 3) and out["rgb"].dtype == np.float32
      assert out["depth"].dtype == np.float32 and out["part"].dtype == np.int32
      fg = out["part"] >= 0
      assert np.array_equal(fg, out["depth"] > 0)
      assert 0.05 < fg.mean() < 0.95, "object should fill a good part of the view"
      assert np.all(out["rgb"][~fg] == 1.0)
      pts = world_points(out["depth"], ex, K)[fg].astype(np.float64)
      d = np.stack([trimesh.proximity.closest_point(pm, pts)[1] if len(pm.faces) else
                    np.full(len(pts), np.inf) for pm in parts], 1)  # [n, parts]
      dmin = d.min(1)
      assert dmin.max() < 1e-4 * render.EXTENT, (obj.name, dmin.max())
      lab = out["part"][fg]
      d_lab = d[np.arange(len(lab)), lab]
      # the label is the part of the nearest surface (ties only where parts touch)
      assert np.all(d_lab - dmin < 1e-5), (obj.name, (d_lab - dmin).max())
      assert len(np.unique(lab)) >= 2 or obj.num_parts == 1


def test_texture_lookup_and_white_background(tmp_path):
  """A textured box seen head-on shows its texture's variation; the background is white."""
  obj = load_object(generate_object("box_with_lid", 5, tmp_path / "b"))
  K = cameras.intrinsics(56, 56, 40.0)
  ex = cameras.look_at([20.0], [-90.0], 3.0)[0]
  out = render.render_frame(obj, np.zeros(1), ex, K, 56, 56)
  fg = out["part"] >= 0
  assert np.std(out["rgb"][fg], axis=0).max() > 0.02  # texture detail, not a flat colour
  assert np.all(out["rgb"][~fg] == 1.0)


def test_bad_inputs(tmp_path):
  obj = load_object(FIX)
  K = cameras.intrinsics(14, 14, 40.0)
  ex = cameras.look_at([10.0], [0.0], 3.0)[0]
  with pytest.raises(ValueError, match="extri must be"):
    render.render_frame(obj, [0.0], ex[:3, :3], K, 14, 14)
  with pytest.raises(ValueError, match="positive"):
    render.render_frame(obj, [0.0], ex, K, 0, 14)
  with pytest.raises(ValueError, match="expected 1 joint values"):
    render.render_frame(obj, [0.0, 1.0], ex, K, 14, 14)
  with pytest.raises(ValueError, match="non-finite"):
    render.render_frame(obj, [0.0], ex * np.nan, K, 14, 14)


def test_cameras_layouts():
  rng = np.random.default_rng(3)
  ex, e, a = cameras.training_cameras(rng, 2.5)
  assert ex.shape == (48, 3, 4)
  assert np.all((e[:40] >= 0) & (e[:40] <= 72)) and np.all((e[40:] >= 72) & (e[40:] <= 85))
  # stratified: each of the 5 x 8 main bins holds exactly one camera
  bins = set(zip((e[:40] // (72 / 5)).astype(int), ((a[:40] + 180) // 45).astype(int)))
  assert len(bins) == 40
  R = ex[:, :, :3]
  np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-6)
  C = -np.einsum("nji,nj->ni", R, ex[:, :, 3])
  np.testing.assert_allclose(np.linalg.norm(C, axis=1), 2.5, rtol=1e-5)
  # looking at the centre (optical axis through the origin) and no roll (x axis horizontal)
  np.testing.assert_allclose(np.einsum("ni,ni->n", R[:, 2], -C / 2.5), 1.0, atol=1e-5)
  np.testing.assert_allclose(R[:, 0, 2], 0.0, atol=1e-6)
  ev, ee, ea = cameras.eval_cameras(rng, 2.0)
  assert ev.shape == (16, 3, 4)
  assert np.all((ee[:4] >= 5) & (ee[:4] <= 60)) and np.all((ee[4:] >= 0) & (ee[4:] <= 90))
  top = cameras.look_at([90.0], [30.0], 1.0)
  assert np.all(np.isfinite(top))
