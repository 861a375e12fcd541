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
      parts.append(
        trimesh.Trimesh(
          scene.tris[m].reshape(-1, 3).astype(np.float64),
          np.arange(3 * m.sum()).reshape(-1, 3),
          process=False,
        )
      )
    for ex in _camera(scene, rng):
      out = render.render_frame(scene, None, ex, K, H, W)
      assert out["rgb"].shape == (H, W, 3) and out["rgb"].dtype == np.float32
      assert out["depth"].dtype == np.float32 and out["part"].dtype == np.int32
      fg = out["part"] >= 0
      assert np.array_equal(fg, out["depth"] > 0)
      assert 0.05 < fg.mean() < 0.95, "object should fill a good part of the view"
      assert np.all(out["rgb"][~fg] == 1.0)
      pts = world_points(out["depth"], ex, K)[fg].astype(np.float64)
      d = np.stack(
        [
          trimesh.proximity.closest_point(pm, pts)[1]
          if len(pm.faces)
          else np.full(len(pts), np.inf)
          for pm in parts
        ],
        1,
      )  # [n, parts]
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
  np.testing.assert_allclose(
    R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-6
  )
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


# --- the fast renderer (culled rays, batched views, table shading) against its reference twin ---


def _assert_same(fast, ref, what):
  for k in ("rgb", "depth", "part"):
    assert fast[k].dtype == ref[k].dtype and fast[k].shape == ref[k].shape, (what, k)
    # bitwise: the fast path must not change a single value
    assert np.array_equal(fast[k].view(np.uint8), ref[k].view(np.uint8)), (
      what,
      k,
      int((fast[k] != ref[k]).sum()),
    )


def _build_cameras(obj, seed, n_states=2):
  """States and cameras as the dataset builder makes them (the object fills each view)."""
  from artsplat_jax.data import build

  plan = build.plan_object(obj, "train", seed, num_states=n_states)
  return plan


def _random_procedural(tmp_path, seed):
  from artsplat_jax.data.procedural import CATEGORIES

  rng = np.random.default_rng(seed)
  cat = CATEGORIES[rng.integers(len(CATEGORIES))]
  return load_object(generate_object(cat, int(rng.integers(1 << 20)), tmp_path / f"r{seed}"))


@pytest.mark.parametrize("which", ["fixture", "procedural"])
def test_fast_render_is_bit_identical_to_reference(tmp_path, which):
  obj = load_object(FIX) if which == "fixture" else _random_procedural(tmp_path, 11)
  plan = _build_cameras(obj, seed=5)
  rng = np.random.default_rng(1)
  for H, W in ((48, 48), (37, 52)):
    K = cameras.intrinsics(H, W, plan["fov"])
    for s in range(2):
      scene = render.build_scene(obj, plan["states"][s], plan["center"], plan["scale"])
      views = np.sort(rng.choice(plan["extrinsics"].shape[1], 12, replace=False))
      ex = plan["extrinsics"][s, views]
      batch = render.raycast_views(scene, None, ex, K, H, W)
      for i, e in enumerate(ex):
        ref = render.render_frame_reference(scene, None, e, K, H, W)
        assert (ref["part"] >= 0).any()
        _assert_same(render.render_frame(scene, None, e, K, H, W), ref, (obj.name, s, i))
        _assert_same({k: v[i] for k, v in batch.items()}, ref, (obj.name, s, i, "views"))
  # from the object (scene built inside), with per-view K [V, 3, 3]
  K = cameras.intrinsics(40, 40, plan["fov"])
  out = render.raycast_views(
    obj, plan["states"][1], plan["extrinsics"][1, :3], np.stack([K] * 3), 40, 40
  )
  for i in range(3):
    ref = render.render_frame_reference(obj, plan["states"][1], plan["extrinsics"][1, i], K, 40, 40)
    _assert_same({k: v[i] for k, v in out.items()}, ref, "obj")


def test_fast_render_close_and_inside_cameras(tmp_path):
  """Cameras with geometry beside or behind them (no culling for that view) and far ones."""
  obj = load_object(generate_object("cabinet", 4, tmp_path / "c"))
  scene = render.build_scene(obj, np.full(len(obj.joints), 0.7))
  K = cameras.intrinsics(40, 40, 60.0)
  exs = cameras.look_at([0.0, 30.0, 10.0, 45.0], [10.0, -60.0, 100.0, 30.0], [0.05, 0.3, 0.6, 9.0])
  out = render.raycast_views(scene, None, exs, K, 40, 40)
  for i, e in enumerate(exs):
    ref = render.render_frame_reference(scene, None, e, K, 40, 40)
    _assert_same({k: v[i] for k, v in out.items()}, ref, i)
    cand = render.candidate_pixels(scene, e, K, 40, 40)
    hit = np.flatnonzero(ref["part"].reshape(-1) >= 0)
    assert np.isin(hit, cand).all()
  # the camera inside the object's box casts every ray; the far one only a small window
  assert len(render.candidate_pixels(scene, exs[0], K, 40, 40)) == 40 * 40
  assert len(render.candidate_pixels(scene, exs[3], K, 40, 40)) < 0.2 * 40 * 40


def test_candidate_pixels_cover_every_hit_and_cull(tmp_path):
  obj = _random_procedural(tmp_path, 3)
  plan = _build_cameras(obj, seed=2)
  H = W = 64
  K = cameras.intrinsics(H, W, plan["fov"])
  scene = render.build_scene(obj, plan["states"][0], plan["center"], plan["scale"])
  ex = plan["extrinsics"][0]
  cand = render.candidate_pixels(scene, ex, np.broadcast_to(K, (len(ex), 3, 3)), H, W)
  assert np.all(np.diff(cand) > 0)
  hits = np.concatenate(
    [
      v * H * W
      + np.flatnonzero(
        render.render_frame_reference(scene, None, e, K, H, W)["part"].reshape(-1) >= 0
      )
      for v, e in enumerate(ex)
    ]
  )
  assert np.isin(hits, cand).all()  # conservative
  assert len(cand) < 0.8 * len(ex) * H * W  # and it does cull (the object fills ~1/3 of a view)


def test_big_mesh_culling_by_triangle_runs(monkeypatch):
  """Above _MAX_HULLS triangles, the boxes are AABBs of runs of triangles: still exact."""
  obj = load_object(FIX)
  monkeypatch.setattr(render, "_MAX_HULLS", 64)
  scene = render.build_scene(obj, [0.6])
  assert render._hulls(scene).shape[1:] == (8, 3) and len(render._hulls(scene)) <= 64
  rng = np.random.default_rng(0)
  K = cameras.intrinsics(40, 40, 45.0)
  for e in _camera(scene, rng, n=4):
    _assert_same(
      render.render_frame(scene, None, e, K, 40, 40),
      render.render_frame_reference(scene, None, e, K, 40, 40),
      "runs",
    )


def test_shade_tables_match_reference_with_mixed_materials(tmp_path):
  """Textured, untextured and mixed scenes; random hits (including uv outside [0, 1])."""
  obj = load_object(generate_object("microwave", 2, tmp_path / "m"))
  rng = np.random.default_rng(0)
  for mode in ("textured", "mixed", "untextured"):
    scene = render.build_scene(obj, [0.3] * len(obj.joints))
    if mode != "textured":
      drop = rng.random(len(scene.face_tex)) < 0.5 if mode == "mixed" else slice(None)
      scene.face_tex = scene.face_tex.copy()
      scene.face_tex[drop] = -1
    n = 5000
    prim = rng.integers(0, len(scene.tris), n).astype(np.int32)
    u = rng.uniform(-0.2, 1.2, n).astype(np.float32)
    v = rng.uniform(-0.2, 1.2, n).astype(np.float32)
    dirs = rng.standard_normal((n, 3)).astype(np.float32)
    fast = render._shade(scene, prim, u, v, dirs)
    ref = render._shade_reference(scene, prim, u, v, dirs)
    assert fast.dtype == ref.dtype == np.float32
    assert np.array_equal(fast.view(np.uint32), ref.view(np.uint32)), mode


def test_frac_is_python_remainder_bitwise():
  rng = np.random.default_rng(0)
  x = np.concatenate(
    [
      rng.standard_normal(200000) * 10.0 ** rng.integers(-8, 6, 200000),
      [
        0.0,
        -0.0,
        1.0,
        -1.0,
        -2.0,
        3.0,
        1e-30,
        -1e-30,
        -1e-9,
        0.5,
        -0.5,
        np.float32(1) - np.float32(2**-24),
        -np.float32(2**-24),
        2.0**23 + 1,
        -(2.0**23) - 1,
        2.0**30,
        -(2.0**30),
      ],
    ]
  ).astype(np.float32)
  np.testing.assert_array_equal(render._frac(x).view(np.uint32), (x % 1.0).view(np.uint32))
