"""GIF/MP4 writing (frame delay, MP4 readable), sweeps of parts without observed motion, and
strict JSON in every JSON output."""

import dataclasses
import json
import math

import numpy as np
import pytest
from helpers.infer import synthetic_preds

from artsplat_jax import io_json
from artsplat_jax.infer import export
from artsplat_jax.infer.reconstruction import PostConfig, postprocess


def _strict_loads(text):
  def bad(c):
    raise AssertionError(f"non-strict JSON constant {c}")

  return json.loads(text, parse_constant=bad)


@pytest.fixture(scope="module")
def recon():
  rec = postprocess(synthetic_preds(n_per_part=300, with_drawer=False), PostConfig(voxel_size=None))
  rec.height = rec.width = 48
  assert len(rec.parts) == 1 and rec.parts[0].type_name == "revolute"
  return rec


@pytest.fixture
def seen_once(recon):
  """The door seen in state 1 only (value NaN in state 0), as the tiny model's parts are."""
  p = recon.parts[0]
  part = dataclasses.replace(p, values=np.array([np.nan, p.values[1]]))
  return dataclasses.replace(recon, parts=[part])


def test_gif_frame_delay_is_one_over_fps(tmp_path):
  from PIL import Image

  frames = [np.full((16, 16, 3), 40 * i, np.uint8) for i in range(4)]
  p = export.write_animation(tmp_path / "a.gif", frames, fps=10)
  with Image.open(p) as im:
    assert im.n_frames == 4
    assert im.info["duration"] == 100  # ms: 1/10 s (was 0: read 0.1 as milliseconds)
    assert im.info.get("loop") == 0


@pytest.mark.filterwarnings("ignore:os.fork")  # JAX warns when ffmpeg is spawned to read
def test_mp4_has_every_frame_at_the_rate(tmp_path):
  import imageio.v2 as imageio

  frames = [np.full((15, 21, 3), 40 * i, np.uint8) for i in range(5)]  # odd size: padded
  p = export.write_animation(tmp_path / "a.mp4", frames, fps=10)
  r = imageio.get_reader(str(p))
  try:
    got = [f for f in r]
    meta = r.get_meta_data()
  finally:
    r.close()
  assert len(got) == 5 and got[0].shape == (16, 22, 3) and meta["fps"] == 10
  assert abs(float(got[4].mean()) - 160) < 6 and abs(float(got[0].mean())) < 6
  with pytest.raises(ValueError, match="gif or .mp4"):
    export.write_animation(tmp_path / "a.avi", frames)


def test_parts_without_observed_motion_sweep_their_range_and_say_so(recon, seen_once):
  assert export.unobserved_motion(recon) == [] and export.motion_note(recon) is None
  assert export.unobserved_motion(seen_once) == [1]
  tg = np.array(export.sweep_targets(seen_once, [-0.25, 0.0, 0.5, 1.0, 1.25]))[:, 0]
  hi = float(seen_once.parts[0].values[1])
  np.testing.assert_allclose(tg, [0.0, 0.0, hi / 2, hi, hi], atol=1e-6)
  # the state PLYs of such a reconstruction coincide: the message says so, and says why
  note = export.motion_note(seen_once)
  assert "no part moved" in note and "identical" in note and "estimated range" in note
  j = export.joints_dict(seen_once)
  assert note in j["message"]
  # a moving part keeps the states' interpolation
  np.testing.assert_allclose(
    np.array(export.sweep_targets(recon, [0.0, 1.0]))[:, 0], recon.parts[0].values, atol=1e-6
  )


def test_sweep_of_a_part_seen_once_moves(seen_once, tmp_path):
  import imageio.v3 as iio

  gif, mp4 = export.write_sweep(tmp_path / "sweep", seen_once, ts=[0.0, 1.0])
  assert gif.suffix == ".gif" and mp4.suffix == ".mp4" and mp4.stat().st_size > 0
  frames = iio.imread(gif, index=None)
  assert np.abs(frames[0].astype(int) - frames[1].astype(int)).sum() > 0  # not a still


def test_json_outputs_are_strict(seen_once, tmp_path):
  text = export.write_joints_json(tmp_path / "j.json", seen_once).read_text()
  j = _strict_loads(text)
  assert j["parts"][0]["values"][0] is None
  _strict_loads(export.write_cameras_json(tmp_path / "c.json", seen_once).read_text())
  obj = dict(
    a=float("nan"),
    b=[np.float32(np.inf), np.int64(3)],
    c=np.array([1.5, np.nan]),
    d=(True, None),
    e={1: -math.inf},
  )
  back = _strict_loads(io_json.dumps(obj))
  assert back == dict(a=None, b=[None, 3], c=[1.5, None], d=[True, None], e={"1": None})
  from artsplat_jax.eval.report import write_report

  paths = write_report(
    tmp_path / "rep", dict(aggregates={}, objects=[]), meta=dict(cd=float("nan"))
  )
  assert _strict_loads(open(paths["json"]).read())["cd"] is None


def test_metrics_jsonl_is_strict(tmp_path):
  from artsplat_jax.train.logging import MetricWriter

  w = MetricWriter(tmp_path)
  w.write(1, dict(total=float("nan"), pose=1.0))
  w.close()
  rec = _strict_loads((tmp_path / "metrics.jsonl").read_text().splitlines()[0])
  assert rec["total"] is None and rec["pose"] == 1.0
