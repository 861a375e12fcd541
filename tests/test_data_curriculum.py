"""Training curricula of the stored pipeline: the view-baseline schedule (views near the first
one, widening to the whole hemisphere), single-joint object filtering, and that both keep the
pipeline deterministic and exactly resumable."""

import numpy as np
import pytest
from helpers.data import build_store

from artsplat_jax.data import cameras, pipeline
from artsplat_jax.data.pipeline import PipelineConfig, curriculum_views, view_spread_deg


@pytest.fixture(scope="module")
def root(tmp_path_factory):
  r = build_store(
    tmp_path_factory.mktemp("cur") / "ds", train=6, val=1, test=0, size=28, states=3, views=48
  )
  return r


def _axis_angles(extri):
  """Angle (deg) between each camera's optical axis and the first camera's. [..., 3, 4]."""
  f = np.asarray(extri)[..., 2, :3].reshape(-1, 3)
  return np.degrees(np.arccos(np.clip(f @ f[0], -1.0, 1.0)))


def test_spread_schedule():
  assert view_spread_deg(0, 20.0, 100) == 20.0
  assert view_spread_deg(50, 20.0, 100) == 100.0
  assert view_spread_deg(100, 20.0, 100) == 180.0
  assert view_spread_deg(10_000, 20.0, 100) == 180.0
  assert view_spread_deg(5, 20.0, 0) == 180.0  # no ramp: no constraint


def test_curriculum_views_stay_within_the_spread():
  rng = np.random.default_rng(0)
  e, a = cameras.layout_angles(rng, cameras.TRAIN_LAYERS)
  ex = np.stack([cameras.look_at(e, a, 2.0)] * 3)  # [3 states, 48, 3, 4]
  fwd = ex[0, :, 2, :3]
  for spread in (0.0, 25.0, 60.0):
    for seed in range(20):
      v = curriculum_views(ex, np.array([0, 2]), 4, spread, np.random.default_rng(seed))
      assert v.shape == (2, 4) and len(set(v[0])) == 4 and len(set(v[1])) == 4
      ang = np.degrees(np.arccos(np.clip(fwd @ fwd[v[0, 0]], -1, 1)))  # from the first view
      for i, need in ((0, 3), (1, 4)):
        chosen = ang[v[i, 1:]] if i == 0 else ang[v[i]]
        cand = np.delete(ang, v[0, 0]) if i == 0 else ang
        # within the spread, or (too few qualify) the nearest `need` views
        bound = max(spread, np.sort(cand)[need - 1])
        assert chosen.max() <= bound + 1e-4, (spread, seed, i, chosen, bound)
  # the whole hemisphere: views far from the first occur
  far = [
    _axis_angles(np.concatenate([ex[0, w[0]], ex[1, w[1]]])).max()
    for w in (
      curriculum_views(ex, np.array([0, 1]), 4, 180.0, np.random.default_rng(s)) for s in range(10)
    )
  ]
  assert max(far) > 90.0


def _cfg(root, **kw):
  return PipelineConfig(root=str(root), batch_size=2, shard_index=0, shard_count=1, **kw)


def test_pipeline_curriculum_narrow_then_wide_and_resumable(root):
  ramp = 6
  it = iter(pipeline.make_dataset(_cfg(root, view_curriculum=(45.0, ramp))))
  batches = [next(it) for _ in range(ramp + 2)]
  for step, b in enumerate(batches):
    spread = view_spread_deg(step, 45.0, ramp)
    for i in range(2):
      # optical-axis angles are frame independent (canonical extrinsics); a 45 deg cone
      # holds >= 4 of the 48 stratified views of any state, so no top-up happens here
      ang = _axis_angles(b["extrinsics"][i])
      assert ang.max() <= spread + 0.05, (step, ang)
  # exact resume of the curriculum position
  it = iter(pipeline.make_dataset(_cfg(root, view_curriculum=(45.0, ramp))))
  for _ in range(3):
    next(it)
  st = it.get_state()
  want = [next(it) for _ in range(2)]
  it2 = iter(pipeline.make_dataset(_cfg(root, view_curriculum=(45.0, ramp))))
  it2.set_state(st)
  got = [next(it2) for _ in range(2)]
  assert all(np.array_equal(x[k], y[k]) for x, y in zip(want, got) for k in x)
  for k in want[0]:
    assert np.array_equal(want[0][k], batches[3][k])


def test_max_joints_keeps_single_joint_objects(root):
  names = pipeline.store.read_manifest(root)["splits"]["train"]
  counts = [pipeline.num_joints(root, n) for n in names]
  assert min(counts) <= 1 < max(counts), counts  # the fixture has both kinds
  it = iter(pipeline.make_dataset(_cfg(root, max_joints=1)))
  for _ in range(6):
    b = next(it)
    assert np.all(np.sum(b["part_valid"][:, 1:] & (b["joint_type"][:, 1:] > 0), axis=1) <= 1)
  with pytest.raises(ValueError, match="max_joints=0"):
    pipeline.make_dataset(_cfg(root, max_joints=0))


def _mixes_types(b, i):
  """Whether example i of batch b has both a revolute and a prismatic joint."""
  t = b["joint_type"][i][b["part_valid"][i]]
  return bool(np.any(t == 1) and np.any(t == 2))


def test_mixed_type_repeat_draws_mixed_objects_k_times(root):
  names = pipeline.store.read_manifest(root)["splits"]["train"]
  mixed = [n for n in names if len(set(pipeline.joint_types(root, n))) > 1]
  assert 0 < len(mixed) < len(names), mixed  # the fixture has both kinds
  for k in (1, 3):
    it = iter(pipeline.make_dataset(_cfg(root, mixed_type_repeat=k, num_epochs=1)))
    seen = [_mixes_types(b, i) for b in it for i in range(b["images"].shape[0])]
    # one epoch: every object once, the mixed ones k times (drop_remainder may cut one batch)
    total = len(names) + (k - 1) * len(mixed)
    assert total - 1 <= len(seen) <= total
    assert sum(seen) >= k * len(mixed) - 1 and len(seen) - sum(seen) >= len(names) - len(mixed) - 1
  with pytest.raises(ValueError, match="mixed_type_repeat must be >= 1"):
    pipeline.make_dataset(_cfg(root, mixed_type_repeat=0))


def test_mixed_type_repeat_shapes_the_training_stream_only(root, monkeypatch):
  from artsplat_jax.train import data as data_lib
  from configs import tiny_probe

  c = tiny_probe.get_config("mixed4")
  c.data.root = str(root)
  assert c.data.mixed_type_repeat == 4 and tiny_probe.get_config().data.mixed_type_repeat == 1
  got = {}

  def spy(cfg):
    got[cfg.split] = cfg.mixed_type_repeat
    return []

  monkeypatch.setattr(pipeline, "make_dataset", spy)
  for split in ("train", "val"):
    data_lib.make_iterator(c.data, split, process_index=0, process_count=1)
  assert got == {"train": 4, "val": 1}  # validation measures the stored distribution


def test_curricula_refused_for_the_on_the_fly_source():
  with pytest.raises(ValueError, match="stored datasets only"):
    pipeline.make_procedural_dataset(PipelineConfig(view_curriculum=(20.0, 10)))
  with pytest.raises(ValueError, match="stored datasets only"):
    pipeline.make_procedural_dataset(PipelineConfig(mixed_type_repeat=2))


def test_downsampled_pipeline_keeps_the_contract(root):
  full = next(iter(pipeline.make_dataset(_cfg(root))))
  half = next(iter(pipeline.make_dataset(_cfg(root, downsample=2))))
  assert half["images"].shape == full["images"].shape[:3] + (14, 14, 3)
  assert half["joint_map"].shape == full["joint_map"].shape[:3] + (14, 14, 11)
  # same objects, states and views (the RNG stream is unchanged), intrinsics halved
  np.testing.assert_array_equal(half["object_index"], full["object_index"])
  np.testing.assert_allclose(half["intrinsics"][..., :2, :], full["intrinsics"][..., :2, :] / 2)
  # the coarse mask is inside the fine one, and r̄ normalization holds on it
  assert half["mask"].sum() > 0.5 * full["mask"].sum() / 4
  d = np.linalg.norm(half["points"], axis=-1)
  for i in range(2):
    assert abs(d[i][half["mask"][i]].mean() - 1.0) < 1e-3
