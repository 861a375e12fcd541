"""reconstruction.npz round trip and `artsplat render` from a saved reconstruction."""

import numpy as np
import pytest
from helpers.infer import synthetic_preds

from artsplat_jax import cli
from artsplat_jax.infer import export, rerender
from artsplat_jax.infer.reconstruction import PostConfig, postprocess
from artsplat_jax.infer.reconstruction_file import load_reconstruction
from artsplat_jax.infer.rendering import render_state


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
  rec = postprocess(synthetic_preds(n_per_part=300), PostConfig(voxel_size=None))
  rec.height = rec.width = 48
  rec.intrinsics[..., :2, 2] = 24.0
  rec.parts[0].warning = "a warning"
  out = tmp_path_factory.mktemp("out")
  export.export_all(out, rec, gifs=False, rbar=2.5)
  return rec, out


def test_round_trip_keeps_every_field(saved):
  rec, out = saved
  back, info = load_reconstruction(out)
  for k in (
    "means",
    "quats",
    "scales",
    "opacities",
    "sh",
    "state",
    "part",
    "extrinsics",
    "intrinsics",
  ):
    np.testing.assert_array_equal(getattr(back, k), getattr(rec, k), err_msg=k)
  assert (back.height, back.width, back.message) == (rec.height, rec.width, rec.message)
  assert len(back.parts) == len(rec.parts) == 2
  for a, b in zip(back.parts, rec.parts):
    assert (a.index, a.joint_type, a.support, a.warning) == (
      b.index,
      b.joint_type,
      b.support,
      b.warning,
    )
    np.testing.assert_array_equal(a.axis, b.axis)
    np.testing.assert_array_equal(a.pivot, b.pivot)
    np.testing.assert_array_equal(a.values, b.values)
    assert a.diagnostics.keys() == b.diagnostics.keys()
  assert info["rbar"] == 2.5 and info["canonical_from_gravity"].shape == (4, 4)
  np.testing.assert_allclose(info["canonical_from_gravity"][:3, 2], info["up"])
  # the saved file loads without pickles and the PLYs carry the same part labels
  assert np.load(out / "reconstruction.npz", allow_pickle=False)["part"].shape == rec.part.shape
  np.testing.assert_array_equal(export.read_ply(out / "gaussians_state1.ply").part, rec.part)


def test_bad_files_are_named(tmp_path):
  with pytest.raises(FileNotFoundError, match="no saved reconstruction"):
    load_reconstruction(tmp_path)
  (tmp_path / "reconstruction.npz").write_bytes(b"PK\x03\x04 truncated")
  with pytest.raises(ValueError, match="reconstruction.npz"):
    load_reconstruction(tmp_path)
  np.savez(tmp_path / "other.npz", x=np.zeros(2))
  with pytest.raises(ValueError, match="format"):
    load_reconstruction(tmp_path / "other.npz")


def test_render_command_matches_direct_renders(saved, tmp_path):
  from PIL import Image

  rec, out = saved
  back, _ = load_reconstruction(out)
  png = tmp_path / "a.png"
  assert cli.main(["render", str(out), "--state", "0.5", "--out", str(png)]) == 0
  img = np.asarray(Image.open(png))
  assert img.shape == (48, 48, 3)
  np.testing.assert_array_equal(img, rerender.render_view(back, 0.5))
  # --camera K is input camera K (state-major); the door moves with --state
  assert cli.main(["render", str(out), "--camera", "3", "--state", "1", "--out", str(png)]) == 0
  exp = render_state(rec, 1.0, rec.extrinsics[1, 1][None], rec.intrinsics[1, 1][None])["color"]
  np.testing.assert_allclose(np.asarray(Image.open(png)) / 255.0, exp[0], atol=1 / 255 + 1e-6)
  a = rerender.render_view(back, 0.0, camera=0)
  b = rerender.render_view(back, 1.0, camera=0)
  assert np.abs(a.astype(int) - b.astype(int)).sum() > 0
  j = rerender.render_view(
    back, {1: float(rec.parts[0].values[1]), 2: float(rec.parts[1].values[1])}, camera=0
  )
  np.testing.assert_array_equal(j, b)
  assert (
    cli.main(
      [
        "render",
        str(out),
        "--azimuth",
        "90",
        "--elevation",
        "30",
        "--joint",
        "1=0.5",
        "--out",
        str(png),
      ]
    )
    == 0
  )


def test_render_sweep_and_orbit(saved, tmp_path):
  import imageio.v3 as iio
  from PIL import Image

  _, out = saved
  gif = tmp_path / "s.gif"
  assert (
    cli.main(["render", str(out), "--sweep", "--frames", "4", "--fps", "5", "--out", str(gif)]) == 0
  )
  frames = iio.imread(gif, index=None)
  assert frames.shape[0] == 6  # 4 there, 2 back
  assert Image.open(gif).info["duration"] == 200  # 1 / fps seconds per frame
  assert cli.main(["render", str(out), "--orbit", "--frames", "3", "--out", str(gif)]) == 0
  assert iio.imread(gif, index=None).shape[0] == 3


def test_render_errors_are_clear(saved, tmp_path, capsys):
  _, out = saved
  png = str(tmp_path / "x.png")
  assert cli.main(["render", str(tmp_path / "nope"), "--out", png]) == 2
  assert "no saved reconstruction" in capsys.readouterr().err
  assert cli.main(["render", str(out), "--camera", "9", "--out", png]) == 2
  assert "input cameras 0..3" in capsys.readouterr().err
  assert cli.main(["render", str(out), "--camera", "1", "--azimuth", "3", "--out", png]) == 2
  assert cli.main(["render", str(out), "--joint", "7=0.1", "--out", png]) == 2
  err = capsys.readouterr().err
  assert "no part 7" in err and "moving parts: 1, 2" in err
  assert cli.main(["render", str(out), "--joint", "x", "--out", png]) == 2
  assert cli.main(["render", str(out), "--sweep", "--out", str(tmp_path / "a.avi")]) == 2
  assert ".gif or .mp4" in capsys.readouterr().err
  # the output's kind is checked by its suffix before anything renders (no silent JPEG)
  for args, want in (
    (["--out", str(tmp_path / "x.jpg")], "an image is written as .png"),
    (["--out", str(tmp_path / "noext")], "an image is written as .png"),
    (["--sweep", "--out", png], "an animation (--sweep/--orbit) is written as .gif or .mp4"),
  ):
    assert cli.main(["render", str(out), *args]) == 2
    assert want in capsys.readouterr().err, args
  assert not (tmp_path / "x.jpg").exists()
  # from Python the same check speaks of the path only, not of the CLI's flags
  with pytest.raises(ValueError) as e:
    rerender.save_image(tmp_path / "y.jpg", np.zeros((2, 2, 3), np.uint8))
  assert str(e.value) == f"{tmp_path / 'y.jpg'}: an image is written as .png"
  # another of the output files is named as not the reconstruction, without numpy's pickle hint
  assert cli.main(["render", str(out / "joints.json"), "--out", png]) == 2
  err = capsys.readouterr().err
  assert "not a reconstruction.npz" in err and "pickle" not in err


def test_render_takes_quiet_after_the_subcommand(saved, tmp_path, capsys):
  _, out = saved
  png = tmp_path / "q.png"
  assert cli.main(["render", str(out), "--state", "1", "-q", "--out", str(png)]) == 0
  assert png.is_file() and capsys.readouterr().err == ""
