"""The artsplat command refuses bad output folders and damaged checkpoints with a message (exit
code 2) before any heavy work, checks inputs before loading the model, and has --version, -v/-q
and --overwrite. All in-process and fast (no model forward)."""

import json
import time
import zipfile

import numpy as np
import pytest
from PIL import Image

from artsplat_jax import cli
from artsplat_jax.infer import predict


def _folder(root, states=("a", "b"), views=(2, 2), size=(40, 50)):
  rng = np.random.default_rng(0)
  for s, v in zip(states, views):
    (root / s).mkdir(parents=True)
    for i in range(v):
      Image.fromarray(rng.integers(0, 255, size + (3,), dtype=np.uint8)).save(root / s / f"{i}.png")
  return root


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
  from artsplat_jax import model as model_lib

  cfg = model_lib.ModelConfig.tiny(img_size=56)
  return predict.save_model(tmp_path_factory.mktemp("ck"), cfg, model_lib.init(cfg, 1)[1])


@pytest.fixture
def no_model_load(monkeypatch):
  """Fail the test if the (seconds-long) parameter load is reached."""

  def boom(*a, **k):
    raise AssertionError("load_model was called before the inputs were checked")

  monkeypatch.setattr(predict, "load_model", boom)


def test_out_naming_a_file_is_refused_at_once(tmp_path, capsys, ckpt, no_model_load):
  f = tmp_path / "f"
  f.touch()
  inp = _folder(tmp_path / "in")
  t0 = time.perf_counter()
  assert cli.main(["reconstruct", str(inp), "--out", str(f), "--checkpoint", str(ckpt)]) == 2
  assert "is a file" in capsys.readouterr().err
  assert cli.main(["demo", "--out", str(f), "--oracle", "--no-progress"]) == 2
  assert "is a file" in capsys.readouterr().err
  assert cli.main(["demo", "--out", str(f / "sub"), "--oracle"]) == 2  # parent is the file
  assert "is a file" in capsys.readouterr().err
  assert time.perf_counter() - t0 < 5.0  # refused before any model or rendering work
  with pytest.raises(SystemExit) as e:
    cli.main(["data", "--out", str(f), "--test", "1", "--no-progress"])
  assert e.value.code == 2 and "is a file" in capsys.readouterr().err


def test_damaged_checkpoint_files_are_named(tmp_path, capsys, ckpt):
  inp = _folder(tmp_path / "in")
  trunc = tmp_path / "trunc"
  trunc.mkdir()
  (trunc / "config.json").write_bytes((ckpt / "config.json").read_bytes())
  data = (ckpt / "params.npz").read_bytes()
  (trunc / "params.npz").write_bytes(data[: len(data) // 2])
  with pytest.raises(predict.CorruptCheckpointError, match="params.npz"):
    predict.load_model(trunc)
  assert (
    cli.main(
      [
        "reconstruct",
        str(inp),
        "--out",
        str(tmp_path / "o1"),
        "--checkpoint",
        str(trunc),
        "--no-progress",
      ]
    )
    == 2
  )
  err = capsys.readouterr().err
  assert "params.npz is truncated or damaged" in err and "re-export" in err
  assert "Traceback" not in err

  # One member's bytes flipped (the zip directory still opens): caught while reading.
  flip = tmp_path / "flip"
  flip.mkdir()
  (flip / "config.json").write_bytes((ckpt / "config.json").read_bytes())
  with zipfile.ZipFile(ckpt / "params.npz") as z:
    info = max(z.infolist(), key=lambda i: i.file_size)
  raw = bytearray(data)
  start = info.header_offset + 30 + len(info.filename) + 256  # inside the member's data
  raw[start : start + 64] = bytes(64)
  (flip / "params.npz").write_bytes(bytes(raw))
  with pytest.raises(predict.CorruptCheckpointError, match="params.npz"):
    predict.load_model(flip)

  broken = tmp_path / "broken"
  broken.mkdir()
  (broken / "params.npz").write_bytes(data)
  (broken / "config.json").write_text((ckpt / "config.json").read_text()[:-20])
  assert (
    cli.main(
      [
        "reconstruct",
        str(inp),
        "--out",
        str(tmp_path / "o2"),
        "--checkpoint",
        str(broken),
        "--no-progress",
      ]
    )
    == 2
  )
  err = capsys.readouterr().err
  assert f"{broken / 'config.json'} is not valid JSON" in err and "Traceback" not in err


def test_inputs_are_checked_before_the_model_loads(tmp_path, capsys, ckpt, no_model_load):
  one = _folder(tmp_path / "one", states=("a",), views=(2,))
  assert (
    cli.main(
      [
        "reconstruct",
        str(one),
        "--out",
        str(tmp_path / "o"),
        "--checkpoint",
        str(ckpt),
        "--no-progress",
      ]
    )
    == 2
  )
  assert "at least 2" in capsys.readouterr().err
  ok = _folder(tmp_path / "ok")
  assert (
    cli.main(
      [
        "reconstruct",
        str(ok),
        "--out",
        str(tmp_path / "o"),
        "--size",
        "50",
        "--checkpoint",
        str(ckpt),
        "--no-progress",
      ]
    )
    == 2
  )
  assert "multiple of 14" in capsys.readouterr().err


def test_an_input_error_is_one_line_even_with_progress_bars(tmp_path, capsys, ckpt, no_model_load):
  # with progress bars on (no --no-progress), a bad input folder prints the error line only
  assert cli.main(["reconstruct", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
  err = capsys.readouterr().err
  assert err.strip().splitlines() == [f"artsplat: error: input {tmp_path / 'nope'}: not a folder"]


def test_demo_category_and_evaluate_data_are_checked_first(tmp_path, capsys, no_model_load):
  with pytest.raises(SystemExit) as e:  # argparse: the valid categories are listed
    cli.main(["demo", "--out", str(tmp_path / "d"), "--category", "sofa"])
  assert e.value.code == 2 and "choose from 'cabinet'" in capsys.readouterr().err
  assert not (tmp_path / "d").exists()  # nothing built, nothing loaded
  assert cli.main(["evaluate", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "e")]) == 2
  err = capsys.readouterr().err
  assert "no dataset there" in err and "artsplat data --out" in err and "read_manifest" not in err


def test_post_settings_are_checked_before_the_model_loads(tmp_path, capsys, ckpt, no_model_load):
  ok = _folder(tmp_path / "ok")
  base = ["reconstruct", str(ok), "--out", str(tmp_path / "o"), "--checkpoint", str(ckpt)]
  assert cli.main(base + ["--post", "parts.min_part_size=10", "--post", "voxel=1"]) == 2
  err = capsys.readouterr().err
  assert "unknown post-processing key(s) voxel" in err and "parts.min_part_size" in err
  assert cli.main(["demo", "--out", str(tmp_path / "d"), "--oracle", "--post", "x"]) == 2
  assert "expected KEY=VALUE" in capsys.readouterr().err


def test_nonempty_out_needs_overwrite_which_clears_only_our_outputs(
  tmp_path, capsys, ckpt, no_model_load
):
  from artsplat_jax.infer.export import EXPORT_OUTPUTS

  out = tmp_path / "out"
  (out / "urdf" / "meshes").mkdir(parents=True)
  for name in (
    "gaussians_state0.ply",
    "gaussians_state2.ply",
    "joints.json",
    "sweep.gif",
    "urdf/meshes/link_5.obj",
    "notes.txt",
  ):
    (out / name).write_text("old")
  inp = _folder(tmp_path / "in")
  assert (
    cli.main(
      ["reconstruct", str(inp), "--out", str(out), "--checkpoint", str(ckpt), "--no-progress"]
    )
    == 2
  )
  err = capsys.readouterr().err
  assert "not empty" in err and "--overwrite" in err
  assert (out / "gaussians_state2.ply").is_file()  # nothing touched without --overwrite
  assert cli._check_out(out, overwrite=True, owned=EXPORT_OUTPUTS) is None
  assert (out / "joints.json").is_file()  # cleared only once the inputs are checked
  cli._clear_outputs(out, EXPORT_OUTPUTS)
  assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
  assert cli._check_out(tmp_path / "new" / "folder", owned=EXPORT_OUTPUTS) is None
  assert cli.main(["demo", "--out", str(tmp_path / "in"), "--oracle"]) == 2
  assert "not empty" in capsys.readouterr().err


def test_count_outputs_counts_files(tmp_path):
  from artsplat_jax.infer.export import EXPORT_OUTPUTS

  (tmp_path / "urdf" / "meshes").mkdir(parents=True)
  for name in (
    "gaussians_state0.ply",
    "gaussians_state1.ply",
    "joints.json",
    "urdf/artsplat_object.urdf",
    "urdf/meshes/link_0.obj",
    "urdf/meshes/link_1.obj",
    "mine.txt",
  ):
    (tmp_path / name).write_text("x")
  n, listing = cli._count_outputs(tmp_path, EXPORT_OUTPUTS)
  assert n == 6 and "urdf/ (3 files)" in listing and "mine.txt" not in listing


def test_version_and_verbosity(capsys):
  from absl import logging as absl_logging

  from artsplat_jax import __version__

  with pytest.raises(SystemExit) as e:
    cli.main(["--version"])
  assert e.value.code == 0 and capsys.readouterr().out.strip() == f"artsplat {__version__}"
  args = cli.build_parser().parse_args(["-q", "demo", "-q", "--out", "x"])
  assert args.quiet == 1 and args.verbose == 0  # sub-parser flags override, never reset
  try:
    cli._set_verbosity(-1)
    cli._say("hidden")
    assert capsys.readouterr().out == ""
    assert absl_logging.get_verbosity() == absl_logging.WARNING
    cli._set_verbosity(1)
    cli._say("shown")
    assert capsys.readouterr().out == "shown\n"
    assert absl_logging.get_verbosity() == absl_logging.INFO
  finally:
    cli._set_verbosity(0)


def test_py_typed_marker_ships():
  import pathlib
  import tomllib

  import artsplat_jax

  assert (pathlib.Path(artsplat_jax.__file__).parent / "py.typed").is_file()
  root = pathlib.Path(__file__).resolve().parents[1]
  cfg = tomllib.loads((root / "pyproject.toml").read_text())
  assert "py.typed" in cfg["tool"]["setuptools"]["package-data"]["artsplat_jax"]
  assert any(d.startswith("imageio-ffmpeg") for d in cfg["project"]["dependencies"])


def test_build_says_none_failed(tmp_path, capsys):
  """The data builder's closing line points at errors.json only when something failed."""
  from artsplat_jax.data import build

  assert build.main(["--out", str(tmp_path / "d"), "--no-progress"]) == 0  # nothing to build
  out = capsys.readouterr().out
  assert "none failed" in out and "(see" not in out
  assert json.loads((tmp_path / "d" / "errors.json").read_text()) == {}
