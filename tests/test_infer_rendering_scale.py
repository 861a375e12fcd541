"""Renders of a reconstruction at another pixel grid than its own keep the splats' coverage."""

import numpy as np
import pytest
from helpers.infer import point_like_splats

from artsplat_jax import cli
from artsplat_jax.infer import rerender
from artsplat_jax.infer.reconstruction import Reconstruction
from artsplat_jax.infer.reconstruction_file import save_reconstruction
from artsplat_jax.infer.rendering import grid_eps2d, render_state
from artsplat_jax.splat import EPS2D

SIZE = 24  # the reconstruction's own (the model's) grid


def _point_like_recon() -> Reconstruction:
  """`point_like_splats` of a SIZE² camera (focal 30 px) as a one-state, one-view
  reconstruction at that camera's grid."""
  g, K = point_like_splats(SIZE, 30.0)
  n = g["means"].shape[0]
  return Reconstruction(
    **g,
    state=np.zeros(n, np.int32),
    part=np.zeros(n, np.int32),
    parts=[],
    extrinsics=np.eye(4, dtype=np.float32)[None, None, :3],
    intrinsics=K[None, None],
    height=SIZE,
    width=SIZE,
  )


def test_grid_eps2d_scales_with_the_pixel_area():
  rec = _point_like_recon()
  assert grid_eps2d(rec, SIZE, SIZE) == pytest.approx(EPS2D)
  assert grid_eps2d(rec, 2 * SIZE, 2 * SIZE) == pytest.approx(4 * EPS2D)
  assert grid_eps2d(rec, SIZE // 2, SIZE) == pytest.approx(EPS2D / 2)


def test_finer_renders_keep_the_coverage_and_the_image():
  rec = _point_like_recon()
  E, K = rec.extrinsics[0, 0][None], rec.intrinsics[0, 0][None]
  own = render_state(rec, 0.0, E, K)
  K2, h2, w2 = rerender._scaled(rec, K, 2.0)
  np.testing.assert_allclose(K2[0, :2], 2 * K[0, :2])
  fine = render_state(rec, 0.0, E, K2, h2, w2)
  fixed = render_state(rec, 0.0, E, K2, h2, w2, eps2d=EPS2D)  # the dilation not following
  a_own, a_fine, a_fixed = (r["alpha"].mean() for r in (own, fine, fixed))
  # (the finer pixel centres fall between the splats' centres: a little under the own grid's)
  assert a_own > 0.95 and a_fine > 0.9 and a_fixed < 0.6, (a_own, a_fine, a_fixed)
  # the 2x render box-filtered back to the own grid is the own render, up to the edge pixels
  down = fine["color"][0].reshape(SIZE, 2, SIZE, 2, 3).mean((1, 3))
  inner = (slice(2, -2), slice(2, -2))
  assert np.abs(down[inner] - own["color"][0][inner]).max() < 0.1
  # rerender's scale gives the same image, at the requested size
  img = rerender.render_view(rec, 0.0, scale=2.0, camera=0)
  assert img.shape == (2 * SIZE, 2 * SIZE, 3)
  np.testing.assert_allclose(img / 255.0, fine["color"][0], atol=1 / 255 + 1e-6)
  with pytest.raises(ValueError, match="scale must be a positive"):
    rerender.render_view(rec, 0.0, scale=0.0, camera=0)


def test_render_command_scale(tmp_path, capsys):
  from PIL import Image

  path = save_reconstruction(tmp_path / "rec", _point_like_recon())
  png = tmp_path / "x.png"
  assert cli.main(["render", str(path), "--camera", "0", "--scale", "3", "--out", str(png)]) == 0
  assert Image.open(png).size == (3 * SIZE, 3 * SIZE)
  assert cli.main(["render", str(path), "--scale", "-1", "--out", str(png)]) == 2
  assert "--scale must be positive" in capsys.readouterr().err
