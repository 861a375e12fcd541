"""GT joint maps and example assembly (App. B): invariants, values, and articulation a -> b."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from artsplat_jax import geometry
from artsplat_jax.data import cameras, render
from artsplat_jax.data import joint_map as jm
from artsplat_jax.data.assets import load_object
from artsplat_jax.data.example import assemble_example, world_points, world_to_canonical
from artsplat_jax.data.procedural import generate_object

H = W = 28


def _example(obj, rng, S=2, V=3, fov=45.0):
  center, scale = render.normalization(obj)
  J = len(obj.joints)
  states = rng.random((S, J))
  frames = {k: [] for k in ("rgb", "depth", "part")}
  extri = []
  K = cameras.intrinsics(H, W, fov)
  scenes = [render.build_scene(obj, s) for s in states]
  r = max(np.linalg.norm(sc.tris.reshape(-1, 3), axis=-1).max() for sc in scenes)
  for _s, sc in zip(states, scenes):
    ex, _, _ = cameras.training_cameras(rng, cameras.camera_distance(r, fov))
    ex = ex[rng.choice(48, V, replace=False)]
    out = render.raycast_views(sc, None, ex, K, H, W)
    for k in frames:
      frames[k].append(out[k])
    extri.append(ex)
  f = {k: np.stack(v) for k, v in frames.items()}
  jt = obj.joint_types()
  axes = np.stack([j.axis for j in obj.joints])
  piv = np.stack([(j.pivot - center) * scale for j in obj.joints])
  vals = np.stack([obj.joint_values(s) for s in states]) * np.where(jt == 2, scale, 1.0)
  ex = assemble_example(
    (f["rgb"] * 255).astype(np.uint8),
    f["depth"],
    f["part"],
    np.stack(extri),
    np.broadcast_to(K, (S, V, 3, 3)),
    jt,
    axes,
    piv,
    vals,
    states,
    object_index=5,
  )
  return ex, scenes, states, np.stack(extri)


_articulate = jax.jit(geometry.articulate)


def _articulate_pixels(points, jpx, delta, size=2 * H * W):
  """geometry.articulate of points [n, 3] by per-pixel joint-map rows jpx [n, 11] and delta [n]
  (padded to a fixed size so it compiles once)."""
  n = len(points)

  def pad(x):
    out = np.zeros((size,) + x.shape[1:], x.dtype)
    out[:n] = x
    return jnp.asarray(out)

  moved, _ = _articulate(
    pad(points.astype(np.float32)),
    jnp.tile(jnp.array([1.0, 0, 0, 0]), (size, 1)),
    pad(np.argmax(jpx[:, :3], -1).astype(np.int32)),
    pad(jpx[:, 3:6]),
    pad(jpx[:, 6:9]),
    pad(delta.astype(np.float32)),
  )
  return np.asarray(moved, np.float64)[:n]


CONTRACT = dict(
  images=((2, 3, H, W, 3), np.float32),
  depth=((2, 3, H, W), np.float32),
  mask=((2, 3, H, W), np.bool_),
  part=((2, 3, H, W), np.int32),
  points=((2, 3, H, W, 3), np.float32),
  extrinsics=((2, 3, 3, 4), np.float32),
  intrinsics=((2, 3, 3, 3), np.float32),
  joint_map=((2, 3, H, W, 11), np.float32),
  joint_type=((8,), np.int32),
  joint_axis=((8, 3), np.float32),
  joint_pivot=((8, 3), np.float32),
  joint_value=((2, 8), np.float32),
  part_valid=((8,), np.bool_),
  rbar=((), np.float32),
  state_s=((2, 7), np.float32),
  object_index=((), np.int32),
)


@pytest.mark.parametrize(
  "category,seed", [("cabinet", 0), ("faucet", 1), ("sliding_window", 3), ("refrigerator", 2)]
)
def test_joint_map_invariants_values_and_articulation(category, seed, tmp_path):
  rng = np.random.default_rng(seed)
  obj = load_object(generate_object(category, seed, tmp_path / "o"))
  ex, scenes, states, extri_w = _example(obj, rng)
  for key, (shape, dtype) in CONTRACT.items():
    assert ex[key].shape == shape and ex[key].dtype == dtype, key
  assert int(ex["object_index"]) == 5
  rbar = float(ex["rbar"])
  jmap, part = ex["joint_map"], ex["part"]
  # background all zero, static one-hot
  assert np.all(jmap[part < 0] == 0)
  np.testing.assert_array_equal(
    jmap[part == 0][:, :3], np.broadcast_to([1, 0, 0], (np.sum(part == 0), 3))
  )
  assert np.all(jmap[part == 0][:, 3:] == 0)
  center, scale = render.normalization(obj)
  for k, j in enumerate(obj.joints, start=1):
    sel = part == k
    if not sel.any():
      continue
    inv = jmap[sel][:, :9]
    assert np.all(inv == inv[0]), "channels 0-8 shared by all pixels of a part"
    onehot = np.zeros(3)
    onehot[j.type] = 1
    np.testing.assert_array_equal(inv[0, :3], onehot)
    assert abs(np.linalg.norm(inv[0, 3:6]) - 1) < 1e-5
    # pivot is the axis point closest to the canonical origin: orthogonal to the axis
    assert abs(inv[0, 6:9] @ inv[0, 3:6]) < 1e-5
    for s in range(2):
      vs = jmap[s][part[s] == k]
      if not len(vs):
        continue
      want = obj.joint_values(states[s])[k - 1] * (scale / rbar if j.type == 2 else 1.0)
      ch, other = (9, 10) if j.type == 1 else (10, 9)
      np.testing.assert_allclose(vs[:, ch], want, rtol=1e-5, atol=1e-6)
      assert np.all(vs[:, other] == 0)
      np.testing.assert_allclose(ex["joint_value"][s, k], want, rtol=1e-5, atol=1e-6)
  # canonical geometry is consistent: points = unproject(depth, extrinsics) and frame 0 = identity
  np.testing.assert_allclose(ex["extrinsics"][0, 0], np.eye(3, 4), atol=1e-6)
  pts = world_points(ex["depth"], ex["extrinsics"], ex["intrinsics"])
  np.testing.assert_allclose(pts, ex["points"], atol=1e-5)
  # articulating state-a GT points by the GT joint map reaches the state-b surface
  to_c = world_to_canonical(extri_w[0, 0], rbar)
  extent_c = render.EXTENT / rbar
  for k in range(1, obj.num_parts):
    sel = part[0] == k
    if sel.sum() < 3:
      continue
    jpx = jmap[0][sel]
    delta = np.where(
      jpx[:, 1] > 0, ex["joint_value"][1, k] - jpx[:, 9], ex["joint_value"][1, k] - jpx[:, 10]
    )
    moved = _articulate_pixels(ex["points"][0][sel], jpx, delta)
    # state-b mesh of part k in the canonical frame
    sc = scenes[1]
    tri = sc.tris[sc.face_part == k].reshape(-1, 3).astype(np.float64)
    tri_c = tri @ to_c[:3, :3].T + to_c[:3, 3]
    mesh = trimesh.Trimesh(tri_c, np.arange(len(tri_c)).reshape(-1, 3), process=False)
    d = trimesh.proximity.closest_point(mesh, np.asarray(moved, np.float64))[1]
    assert d.max() < 1e-4 * extent_c, (k, d.max() / extent_c)


def test_joint_table_errors_and_padding():
  t, a, p, v = jm.joint_table([1, 2], np.eye(3)[:2], np.ones((2, 3)), max_parts=3)
  assert t.tolist() == [0, 1, 2, 0] and v.tolist() == [True, True, True, False]
  with pytest.raises(ValueError, match="max_parts"):
    jm.joint_table([1] * 4, np.ones((4, 3)), np.ones((4, 3)), max_parts=3)
  with pytest.raises(ValueError, match="part label"):
    jm.joint_map(np.array([[5]]), t, a, p, np.zeros(4))
