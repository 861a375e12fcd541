"""grain pipeline: contract shapes, determinism, exact resume, sharding, eval layout, on-the-fly."""

import numpy as np
import pytest
import trimesh
from helpers.data import build_store

from artsplat_jax.data import pipeline, store
from artsplat_jax.data.pipeline import PipelineConfig


@pytest.fixture(scope="module")
def root(tmp_path_factory):
  r = build_store(
    tmp_path_factory.mktemp("ds") / "ds", train=5, val=1, test=2, size=28, states=3, views=5
  )
  return r


def _cfg(root, **kw):
  return PipelineConfig(root=str(root), batch_size=2, shard_index=0, shard_count=1, **kw)


def _take(it, n):
  return [next(it) for _ in range(n)]


def _same(a, b):
  return all(np.array_equal(x[k], y[k]) for x, y in zip(a, b) for k in x)


def test_batch_contract(root):
  b = next(iter(pipeline.make_dataset(_cfg(root))))
  B, S, V, H, W = 2, 2, 4, 28, 28
  want = dict(
    images=(B, S, V, H, W, 3),
    depth=(B, S, V, H, W),
    mask=(B, S, V, H, W),
    part=(B, S, V, H, W),
    points=(B, S, V, H, W, 3),
    extrinsics=(B, S, V, 3, 4),
    object_extrinsics=(B, S, V, 3, 4),
    intrinsics=(B, S, V, 3, 3),
    joint_map=(B, S, V, H, W, 11),
    joint_type=(B, 8),
    joint_axis=(B, 8, 3),
    joint_pivot=(B, 8, 3),
    joint_value=(B, S, 8),
    part_valid=(B, 8),
    rbar=(B,),
    state_s=(B, S, 7),
    object_index=(B,),
  )
  assert set(b) == set(want)
  for k, shp in want.items():
    assert b[k].shape == shp, k
  assert b["images"].dtype == np.float32 and b["images"].max() <= 1.0
  assert b["mask"].dtype == np.bool_ and b["part"].dtype == np.int32
  np.testing.assert_allclose(
    b["extrinsics"][:, 0, 0], np.broadcast_to(np.eye(3, 4), (B, 3, 4)), atol=1e-6
  )
  # r̄ normalization: mean foreground distance from camera 0 is 1
  d = np.linalg.norm(b["points"], axis=-1)
  for i in range(B):
    assert abs(d[i][b["mask"][i]].mean() - 1.0) < 1e-3


def test_deterministic_and_seed_dependent(root):
  a = _take(iter(pipeline.make_dataset(_cfg(root))), 4)
  b = _take(iter(pipeline.make_dataset(_cfg(root))), 4)
  c = _take(iter(pipeline.make_dataset(_cfg(root, seed=1))), 4)
  assert _same(a, b)
  assert not _same(a, c)


def test_exact_resume_from_state(root):
  it = iter(pipeline.make_dataset(_cfg(root)))
  _take(it, 3)
  state = it.get_state()
  rest = _take(it, 4)
  it2 = iter(pipeline.make_dataset(_cfg(root)))
  it2.set_state(state)
  assert _same(rest, _take(it2, 4))


def test_shards_are_disjoint_and_cover(root):
  seen = []
  for i in range(2):
    cfg = PipelineConfig(root=str(root), batch_size=0, shard_index=i, shard_count=2, num_epochs=1)
    seen.append({int(e["object_index"]) for e in pipeline.make_dataset(cfg)})
  assert not (seen[0] & seen[1]) and seen[0] | seen[1] == set(range(5))
  with pytest.raises(ValueError, match="shard_index"):
    pipeline.make_dataset(PipelineConfig(root=str(root), shard_index=2, shard_count=2))


def test_eval_layout_and_gt_meshes(root):
  ex = pipeline.load_eval_example(root, 0)
  assert ex["images"].shape == (2, 4, 28, 28, 3)
  assert ex["target_images"].shape == (2, 12, 28, 28, 3)
  assert ex["target_extrinsics"].shape == (2, 12, 3, 4) and ex["target_part"].shape == (
    2,
    12,
    28,
    28,
  )
  # targets are in the same canonical frame: their depth unprojects onto the GT meshes
  from artsplat_jax.data.example import gt_part_meshes, world_points

  assert pipeline.gt_part_meshes is gt_part_meshes  # the old import path still works
  meshes = gt_part_meshes(ex, 1)
  allm = trimesh.util.concatenate([m for m in meshes if len(m.faces)])
  pts = world_points(ex["target_depth"][1], ex["target_extrinsics"][1], ex["target_intrinsics"][1])
  fg = ex["target_depth"][1] > 0
  d = trimesh.proximity.closest_point(allm, pts[fg].astype(np.float64))[1]
  assert d.max() < 1e-3 / float(ex["rbar"])  # depth is stored quantized (~1e-5 of the extent)
  with pytest.raises(ValueError, match="not 'eval'"):
    pipeline.load_eval_example(root, store.read_manifest(root)["splits"]["train"][0], split="train")


def test_on_the_fly_procedural_source():
  cfg = PipelineConfig(
    batch_size=1,
    shard_index=0,
    shard_count=1,
    image_size=28,
    num_views=2,
    categories=("laptop", "box_with_lid"),
    num_objects=10,
  )
  a = _take(iter(pipeline.make_procedural_dataset(cfg)), 2)
  b = _take(iter(pipeline.make_procedural_dataset(cfg)), 2)
  assert _same(a, b)
  assert a[0]["images"].shape == (1, 2, 2, 28, 28, 3) and a[0]["mask"].any()
  assert a[0]["joint_type"][0].tolist()[:2] == [0, 1]


def test_procedural_map_is_thread_safe():
  # grain calls one map instance from several threads, and with a repeated dataset the same
  # object index can be in flight twice; each call must own its scratch folder. (The old shared
  # folder lost a texture file mid-write once in CI; this does not reproduce that race
  # reliably, it pins that concurrent calls, same index included, work.)
  from concurrent.futures import ThreadPoolExecutor

  tf = pipeline.RenderProceduralExample(("laptop", "box_with_lid"), 28, 1, 1, 8, seed=0)
  with ThreadPoolExecutor(4) as pool:
    outs = list(pool.map(lambda i: tf.random_map(i % 2, np.random.default_rng(i)), range(8)))
  assert all(o["mask"].any() for o in outs)


@pytest.mark.slow
def test_worker_processes_match_in_process(root):
  a = _take(iter(pipeline.make_dataset(_cfg(root))), 3)
  b = _take(iter(pipeline.make_dataset(_cfg(root, num_workers=2))), 3)
  assert _same(a, b)


def test_held_out_target_views(root):
  # num_target_views: T more views per state, never one of that state's inputs, in the
  # inputs' canonical frame (the rendering loss's target_weight renders them at GT cameras)
  b = next(iter(pipeline.make_dataset(_cfg(root, num_views=3, num_target_views=2))))
  B, S, T, H, W = 2, 2, 2, 28, 28
  assert b["target_images"].shape == (B, S, T, H, W, 3)
  assert b["target_extrinsics"].shape == (B, S, T, 3, 4)
  assert b["target_intrinsics"].shape == (B, S, T, 3, 3)
  assert b["target_depth"].shape == (B, S, T, H, W) and b["target_part"].shape == (B, S, T, H, W)
  for i in range(B):
    for s in range(S):
      for t in range(T):
        d = np.abs(b["extrinsics"][i, s] - b["target_extrinsics"][i, s, t]).max(axis=(1, 2))
        assert d.min() > 1e-4, "a target view is one of its state's inputs"
  # same frame as the inputs: a target view's GT depth unprojected with its GT camera (pixel
  # centres, canonical frame, lengths / r̄) lands on the surface the input views' points cover
  from scipy.spatial import cKDTree

  tree = cKDTree(b["points"][0][b["mask"][0]])
  j, i = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
  for s in range(S):
    for t in range(T):
      z = b["target_depth"][0, s, t]
      K, E = b["target_intrinsics"][0, s, t], b["target_extrinsics"][0, s, t]
      cam = np.stack([(j - K[0, 2]) / K[0, 0], (i - K[1, 2]) / K[1, 1], np.ones_like(j)], -1)
      cam = (cam * z[..., None])[z > 0]
      world = (cam - E[:, 3]) @ E[:, :3]  # R^T (p - t)
      assert np.median(tree.query(world)[0]) < 0.05, (s, t)
  with pytest.raises(ValueError, match="3 target views"):
    next(iter(pipeline.make_dataset(_cfg(root, num_views=3, num_target_views=3))))
  with pytest.raises(ValueError, match="num_target_views"):
    pipeline.make_procedural_dataset(PipelineConfig(num_target_views=1, image_size=28))
