"""On-disk store and builder: encoding accuracy, single-frame access, resume, error report."""

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from artsplat_jax.data import build, cameras, render, store
from artsplat_jax.data.assets import load_object

FIX = Path(__file__).parent / "fixtures" / "partnet_mobility"


def test_frame_roundtrip_accuracy():
  rng = np.random.default_rng(0)
  rgb = rng.random((28, 42, 3)).astype(np.float32)
  depth = np.where(rng.random((28, 42)) < 0.5, 0.0, rng.uniform(1.5, 2.7, (28, 42))).astype(
    np.float32
  )
  part = np.where(depth > 0, rng.integers(0, 7, (28, 42)), -1)
  blobs, zr = store.encode_frame(rgb, depth, part)
  out = store.decode_frame(blobs, zr, 28, 42)
  assert out["rgb"].dtype == np.uint8 and np.abs(out["rgb"] / 255.0 - rgb).max() <= 0.5 / 255 + 1e-6
  np.testing.assert_array_equal(out["depth"] > 0, depth > 0)
  assert np.abs(out["depth"] - depth).max() <= (zr[1] - zr[0]) / 131068 + 1e-6
  np.testing.assert_array_equal(out["part"], part)
  with pytest.raises(ValueError, match="part labels"):
    store.encode_frame(rgb, depth, part + 200)


def _build(tmp_path, *extra):
  argv = [
    "--out",
    str(tmp_path / "ds"),
    "--train",
    "2",
    "--val",
    "1",
    "--test",
    "1",
    "--size",
    "28",
    "--states",
    "3",
    "--views",
    "5",
    "--workers",
    "1",
    "--no-progress",
    *extra,
  ]
  return build.main(argv), tmp_path / "ds"


def test_build_resume_and_single_frame_access(tmp_path, monkeypatch):
  nfail, root = _build(tmp_path, "--pm-root", str(FIX))
  assert nfail == 0
  man = store.read_manifest(root)
  assert [len(man["splits"][k]) for k in ("train", "val", "test")] in (
    [3, 1, 1],
    [2, 1, 2],
    [2, 2, 1],
  )
  name = man["splits"]["train"][0]
  rec = store.ObjectRecord(root, name)
  assert (rec.num_states, rec.num_views) == (3, 5)
  test = store.ObjectRecord(root, [n for n in man["splits"]["test"] if n.startswith("proc")][0])
  assert (test.num_states, test.num_views) == (2, 16) and test.meta["num_input_views"] == 4
  # a stored frame equals a fresh render of the same plan (depth within the quantization step)
  obj = load_object(rec.object_dir())
  plan = build.plan_object(obj, "train", rec.meta["seed"], num_states=3, num_views=5)
  K = cameras.intrinsics(28, 28, plan["fov"])
  fresh = render.render_frame(obj, plan["states"][2], plan["extrinsics"][2, 4], K, 28, 28)
  f = rec.read_frame(2, 4)
  np.testing.assert_array_equal(f["part"], fresh["part"])
  assert np.abs(f["depth"] - fresh["depth"]).max() < 2e-5
  assert np.abs(f["rgb"] / 255.0 - fresh["rgb"]).max() <= 0.5 / 255 + 1e-6
  np.testing.assert_allclose(rec.extrinsics[2, 4], plan["extrinsics"][2, 4])
  # reading one frame touches only its own bytes (one pread of that frame's span)
  sizes = []
  orig = store.ObjectRecord._pread
  monkeypatch.setattr(
    store.ObjectRecord, "_pread", lambda self, o, n: sizes.append(n) or orig(self, o, n)
  )
  rec.read_frames([0, 1], [[0, 3], [1, 2]])
  assert len(sizes) == 4 and sum(sizes) < (rec.dir / "frames.bin").stat().st_size / 3
  # records pickle (for grain workers) and still read
  rec2 = pickle.loads(pickle.dumps(rec))
  np.testing.assert_array_equal(rec2.read_frame(1, 1)["part"], rec.read_frame(1, 1)["part"])
  # resume: nothing is rebuilt
  mtime = (rec.dir / "frames.bin").stat().st_mtime_ns
  assert _build(tmp_path, "--pm-root", str(FIX))[0] == 0
  assert (rec.dir / "frames.bin").stat().st_mtime_ns == mtime


def test_train_extra_grows_the_train_split_in_place(tmp_path):
  """--train-extra appends train objects after the test split's indices: every existing object
  (val and test included) keeps its name, seed and files; the extras are new objects."""
  base = build.make_jobs(
    build.parse_args(["--out", "x", "--train", "2", "--val", "1", "--test", "1"])
  )
  more = build.make_jobs(
    build.parse_args(
      ["--out", "x", "--train", "2", "--val", "1", "--test", "1", "--train-extra", "2"]
    )
  )
  assert more[: len(base)] == base
  extra = more[len(base) :]
  assert [j["split"] for j in extra] == ["train", "train"]
  assert not {j["name"] for j in extra} & {j["name"] for j in base}
  assert len({j["seed"] for j in more}) == len(more)

  assert _build(tmp_path)[0] == 0
  root = tmp_path / "ds"
  before = store.read_manifest(root)["splits"]
  mtimes = {
    n: (root / "objects" / n / "frames.bin").stat().st_mtime_ns for v in before.values() for n in v
  }
  assert _build(tmp_path, "--train-extra", "1")[0] == 0
  after = store.read_manifest(root)["splits"]
  assert after["val"] == before["val"] and after["test"] == before["test"]
  assert after["train"][:2] == before["train"] and len(after["train"]) == 3
  for n, t in mtimes.items():  # nothing existing was rebuilt
    assert (root / "objects" / n / "frames.bin").stat().st_mtime_ns == t
  assert store.ObjectRecord(root, after["train"][2]).num_states == 3


def test_train_more_blocks_follow_the_extras_with_their_own_categories():
  """--train-more N:CATS appends train objects of those categories after --train-extra's; the
  objects before it keep their names and seeds; bad specs fail at parse time, naming the flag."""
  base_args = ["--out", "x", "--train", "3", "--val", "1", "--test", "1", "--train-extra", "2"]
  base = build.make_jobs(build.parse_args(base_args))
  more = build.make_jobs(
    build.parse_args(base_args + ["--train-more", "3:oven,cabinet", "--train-more", "1:faucet"])
  )
  assert more[: len(base)] == base
  added = more[len(base) :]
  assert [j["split"] for j in added] == ["train"] * 4
  assert {j["category"] for j in added[:3]} == {"oven", "cabinet"}
  assert added[3]["category"] == "faucet"
  assert all(j["name"].startswith(f"proc_{j['category']}_") for j in added)
  assert len({j["seed"] for j in more}) == len(more)  # disjoint seeds across all blocks
  assert not {j["name"] for j in added} & {j["name"] for j in base}
  for bad in ("3", "x:oven", "3:", "3:sofa", "-1:oven"):
    with pytest.raises(SystemExit):
      build.parse_args(base_args + ["--train-more", bad])


def test_broken_object_is_reported_and_skipped(tmp_path):
  pm = tmp_path / "pm"
  (pm / "bad1").mkdir(parents=True)
  (pm / "bad1" / "mobility.urdf").write_text("<robot name='x'><link name='base'>")
  nfail, root = _build(tmp_path, "--pm-root", str(pm))
  assert nfail == 1
  err = json.loads((root / "errors.json").read_text())
  assert list(err) == ["pm_bad1"] and "cannot parse" in err["pm_bad1"]["error"]
  man = store.read_manifest(root)
  assert sum(len(v) for v in man["splits"].values()) == 4
  assert "pm_bad1" not in man["objects"]


@pytest.mark.slow
def test_multiprocess_build_matches_single_process(tmp_path):
  a = tmp_path / "a"
  b = tmp_path / "b"
  common = [
    "--train",
    "3",
    "--test",
    "1",
    "--size",
    "28",
    "--states",
    "2",
    "--views",
    "3",
    "--no-progress",
  ]
  assert build.main(["--out", str(a), "--workers", "1", *common]) == 0
  assert build.main(["--out", str(b), "--workers", "2", *common]) == 0
  ma, mb = store.read_manifest(a), store.read_manifest(b)
  assert ma["splits"] == mb["splits"]
  for name in ma["objects"]:
    ra, rb = store.ObjectRecord(a, name), store.ObjectRecord(b, name)
    assert (ra.dir / "frames.bin").read_bytes() == (rb.dir / "frames.bin").read_bytes()
    np.testing.assert_array_equal(ra.extrinsics, rb.extrinsics)


def _old_encode_frame(rgb, depth, part):
  """The store's encoder before the fast PNG writer (PIL, adaptive filters): the reader must
  decode both, to the same arrays."""
  import io
  import zlib

  from PIL import Image

  rgb8 = np.clip(np.round(np.asarray(rgb) * 255.0), 0, 255).astype(np.uint8)
  buf = io.BytesIO()
  Image.fromarray(rgb8).save(buf, format="PNG", compress_level=1)
  depth = np.asarray(depth, np.float64)
  fg = depth > 0
  zmin, zmax = (float(depth[fg].min()), float(depth[fg].max())) if fg.any() else (0.0, 0.0)
  span = max(zmax - zmin, 1e-12)
  q = np.where(fg, np.round((depth - zmin) / span * 65534) + 1, 0).astype(np.uint16)
  return [
    buf.getvalue(),
    zlib.compress(q.tobytes(), 3),
    zlib.compress(np.asarray(part).astype(np.int8).tobytes(), 3),
  ], (zmin, zmax)


def test_fast_encoder_decodes_like_the_old_one(tmp_path):
  """Rendered frames: the PNG writer gives a valid PNG of the same pixels, depth and part blobs
  are byte-identical to the old encoder's, and the batched encoder equals frame by frame."""
  from artsplat_jax.data.procedural import generate_object

  obj = load_object(generate_object("oven", 1, tmp_path / "o"))
  plan = build.plan_object(obj, "train", 0, num_states=2)
  K = cameras.intrinsics(30, 44, plan["fov"])
  out = render.raycast_views(obj, plan["states"][1], plan["extrinsics"][1, :6], K, 30, 44)
  out["depth"][5] = 0.0  # a frame without foreground
  out["part"][5] = -1
  batch = store.encode_frames(out["rgb"], out["depth"], out["part"])
  assert len(batch) == 6
  for v in range(6):
    new, zr = store.encode_frame(out["rgb"][v], out["depth"][v], out["part"][v])
    assert batch[v][0] == new and batch[v][1] == zr
    old, zr_old = _old_encode_frame(out["rgb"][v], out["depth"][v], out["part"][v])
    assert zr == zr_old and new[1] == old[1] and new[2] == old[2]
    a, b = store.decode_frame(new, zr, 30, 44), store.decode_frame(old, zr_old, 30, 44)
    for k in a:
      np.testing.assert_array_equal(a[k], b[k])
    np.testing.assert_array_equal(
      a["rgb"], np.clip(np.round(out["rgb"][v] * 255.0), 0, 255).astype(np.uint8)
    )
  assert batch[5][1] == (0.0, 0.0)
  with pytest.raises(ValueError, match="part labels"):
    store.encode_frames(out["rgb"], out["depth"], out["part"] + 200)


def test_png_writer_roundtrip_random():
  import io

  from PIL import Image

  rng = np.random.default_rng(1)
  for h, w in ((1, 1), (7, 13), (64, 3)):
    a = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    b = store.png_rgb8(a)
    img = Image.open(io.BytesIO(b))
    assert img.format == "PNG" and img.mode == "RGB" and img.size == (w, h)
    np.testing.assert_array_equal(np.asarray(img), a)
  with pytest.raises(ValueError):
    store.png_rgb8(np.zeros((4, 4, 3), np.float32))
