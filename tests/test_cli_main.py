"""The artsplat command: --help everywhere, clear errors for bad input, end to end (slow)."""

import json

import numpy as np
import pytest
from PIL import Image

from artsplat_jax import cli


@pytest.mark.parametrize(
  "cmd", [[], ["reconstruct"], ["evaluate"], ["demo"], ["data"], ["convert-weights"], ["render"]]
)
def test_help(cmd, capsys):
  with pytest.raises(SystemExit) as e:
    cli.main(cmd + ["--help"])
  assert e.value.code == 0
  out = capsys.readouterr().out
  assert "usage: artsplat" in out


def _folder(tmp_path, states=("a", "b"), views=(2, 2), size=(40, 50)):
  rng = np.random.default_rng(0)
  for s, v in zip(states, views):
    (tmp_path / s).mkdir(parents=True)
    for i in range(v):
      Image.fromarray(rng.integers(0, 255, size + (3,), dtype=np.uint8)).save(
        tmp_path / s / f"{i}.png"
      )
  return tmp_path


@pytest.fixture
def ckpt(tmp_path_factory):
  from artsplat_jax import model as model_lib
  from artsplat_jax.infer.predict import save_model

  cfg = model_lib.ModelConfig.tiny(img_size=56)
  return str(save_model(tmp_path_factory.mktemp("ck"), cfg, model_lib.init(cfg, 1)[1]))


def test_bad_inputs_are_clear_errors(tmp_path, capsys, ckpt):
  one = _folder(tmp_path / "one", states=("a",), views=(2,))
  assert (
    cli.main(["reconstruct", str(one), "--out", str(tmp_path / "o"), "--checkpoint", ckpt]) == 2
  )
  assert "at least 2" in capsys.readouterr().err
  uneq = _folder(tmp_path / "uneq", views=(2, 3))
  assert (
    cli.main(["reconstruct", str(uneq), "--out", str(tmp_path / "o"), "--checkpoint", ckpt]) == 2
  )
  assert "same" in capsys.readouterr().err
  assert (
    cli.main(
      [
        "reconstruct",
        str(uneq),
        "--out",
        str(tmp_path / "o"),
        "--checkpoint",
        str(tmp_path / "nope"),
      ]
    )
    == 2
  )
  assert "missing config.json" in capsys.readouterr().err


def test_demo_without_checkpoint_says_so(tmp_path, capsys, monkeypatch):
  from artsplat_jax.infer import predict

  monkeypatch.setattr(predict, "DEFAULT_CHECKPOINT", tmp_path / "absent")
  assert cli.main(["demo", "--out", str(tmp_path / "d"), "--no-progress"]) == 2
  err = capsys.readouterr().err
  assert "--oracle" in err and "checkpoint" in err


@pytest.mark.slow
def test_reconstruct_end_to_end_with_a_tiny_model(tmp_path, ckpt):
  folder = _folder(tmp_path / "in", size=(70, 90))
  out = tmp_path / "out"
  assert (
    cli.main(["reconstruct", str(folder), "--out", str(out), "--checkpoint", ckpt, "--no-progress"])
    == 0
  )
  joints = json.loads((out / "joints.json").read_text())
  cams = json.loads((out / "cameras.json").read_text())
  assert joints["num_states"] == 2 and len(cams["cameras"]) == 4
  assert cams["image_size"] == [42, 56]
  for f in (
    "gaussians_state0.ply",
    "gaussians_state1.ply",
    "sweep.gif",
    "orbit.gif",
    "sweep.mp4",
    "orbit.mp4",
    "urdf/artsplat_object.urdf",
    "axes/axes_s1_v1.png",
    "reconstruction.npz",
  ):
    assert (out / f).is_file(), f


@pytest.mark.slow
def test_demo_oracle_end_to_end(tmp_path, capsys):
  import re

  def strict(c):
    raise AssertionError(f"non-strict JSON {c}")

  d = tmp_path / "d"
  assert (
    cli.main(
      ["demo", "--out", str(d), "--oracle", "--category", "laptop", "--no-progress", "--no-gifs"]
    )
    == 0
  )
  out = capsys.readouterr().out
  assert "parts found of" in out and "none failed" in out
  m = json.loads((d / "demo_metrics.json").read_text(), parse_constant=strict)
  assert m["n_pred"] == m["n_gt"] == 1 and m["ang"] < 1.0
  assert m["up_error_deg"] < 5.0  # the oracle twin's up is the true up
  n = int(re.search(r"wrote (\d+) files", out).group(1))
  assert n == sum(1 for f in d.rglob("*") if f.is_file())  # counts what it wrote
  # a rerun is refused, then --overwrite replaces the outputs (a stray file stays)
  (d / "gaussians_state7.ply").write_text("stale")
  (d / "mine.txt").write_text("keep")
  assert (
    cli.main(
      ["demo", "--out", str(d), "--oracle", "--category", "laptop", "--no-progress", "--no-gifs"]
    )
    == 2
  )
  assert (
    cli.main(
      [
        "demo",
        "--out",
        str(d),
        "--oracle",
        "--category",
        "laptop",
        "-q",
        "--no-gifs",
        "--overwrite",
      ]
    )
    == 0
  )
  assert not (d / "gaussians_state7.ply").exists() and (d / "mine.txt").is_file()
  _check_twin(d)


def _check_twin(out):
  """The demo's URDF simulates 1 s at rest within its limits, gravity along the estimated
  down, and the saved reconstruction re-renders."""
  import mujoco
  from helpers.sim import simulate_at_rest

  from artsplat_jax.infer import export, frame
  from artsplat_jax.infer.reconstruction_file import load_reconstruction

  urdf = out / "urdf" / "artsplat_object.urdf"
  r = simulate_at_rest(urdf)
  assert r["contacts_at_rest"] == 0 and r["finite"]
  assert r["max_limit_violation"] < 5e-3
  rec, info = load_reconstruction(out)
  assert r["max_body_travel"] < float(np.ptp(rec.means, 0).max())
  C = export.read_urdf_frame(urdf)["canonical_from_urdf"]
  g = C[:3, :3] @ mujoco.MjModel.from_xml_path(str(urdf)).opt.gravity
  np.testing.assert_allclose(g / np.linalg.norm(g), -frame.gravity_frame(rec)["up"], atol=1e-6)
  np.testing.assert_allclose(info["up"], frame.gravity_frame(rec)["up"], atol=1e-9)
  assert (
    cli.main(["render", str(out), "--state", "0.5", "--azimuth", "45", "--out", str(out / "r.png")])
    == 0
  )
  assert (out / "r.png").is_file()


@pytest.mark.slow
def test_demo_model_end_to_end_twin_simulates(tmp_path, capsys):
  assert cli.main(["demo", "--out", str(tmp_path / "d"), "--no-progress", "--no-gifs"]) == 0
  assert "estimated up" in capsys.readouterr().out
  _check_twin(tmp_path / "d")
