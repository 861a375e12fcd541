"""Image loading: VGGT-style resize/crop, RGBA on white, clear errors for bad input."""

import numpy as np
import pytest
from PIL import Image

from artsplat_jax.infer.images import (
  load_image,
  load_labelled_images,
  load_state_folders,
  vggt_resize_crop,
)


def _save(path, arr, mode=None):
  Image.fromarray(arr, mode).save(path)
  return path


def test_resize_crop_shapes():
  assert vggt_resize_crop(np.zeros((480, 640, 3), np.float32), 448).shape == (336, 448, 3)
  assert vggt_resize_crop(np.zeros((800, 400, 3), np.float32), 112).shape == (112, 112, 3)
  with pytest.raises(ValueError, match="multiple of 14"):
    vggt_resize_crop(np.zeros((10, 10, 3)), 100)


def test_rgba_composited_on_white_and_greyscale_rejected(tmp_path):
  rgba = np.zeros((4, 4, 4), np.uint8)
  rgba[..., 0] = 255
  rgba[:2, :, 3] = 255  # top half opaque red, bottom transparent
  img = load_image(_save(tmp_path / "a.png", rgba))
  np.testing.assert_allclose(img[0, 0], [1, 0, 0])
  np.testing.assert_allclose(img[3, 0], [1, 1, 1])
  with pytest.raises(ValueError, match="not RGB"):
    load_image(_save(tmp_path / "g.png", np.zeros((4, 4), np.uint8)))
  (tmp_path / "bad.png").write_bytes(b"not an image")
  with pytest.raises(ValueError, match="cannot be read"):
    load_image(tmp_path / "bad.png")


def test_state_folders(tmp_path):
  rng = np.random.default_rng(0)
  for s in ("a", "b"):
    (tmp_path / s).mkdir()
    for v in range(2):
      _save(tmp_path / s / f"{v}.png", rng.integers(0, 255, (60, 80, 3), dtype=np.uint8))
  images, files = load_state_folders(tmp_path, size=56)
  assert images.shape == (2, 2, 42, 56, 3) and len(files[1]) == 2
  assert 0.0 <= images.min() and images.max() <= 1.0
  (tmp_path / "b" / "1.png").unlink()
  with pytest.raises(ValueError, match="same"):
    load_state_folders(tmp_path, size=56)


def test_labelled_images_need_two_states(tmp_path):
  p = _save(tmp_path / "x.png", np.zeros((28, 28, 3), np.uint8))
  with pytest.raises(ValueError, match="at least 2"):
    load_labelled_images([p, p], ["a", "a"], size=28)
  images, _ = load_labelled_images([p, p, p, p], [0, 1, 0, 1], size=28)
  assert images.shape == (2, 2, 28, 28, 3)


def test_upscaled_tiny_images_warn_naming_them():
  from artsplat_jax.infer import images as img_io

  tiny = [[np.full((8, 8, 3), 0.5, np.float32)] * 2 for _ in range(2)]
  names = [["a/0.png", "a/1.png"], ["b/0.png", "b/1.png"]]
  with pytest.warns(UserWarning, match=r"4 of 4 input images .* 112 px .* a/0.png \(8x8\)"):
    out = img_io.stack_states(tiny, 112, names)
  assert out.shape == (2, 2, 112, 112, 3)
  import warnings

  with warnings.catch_warnings():
    warnings.simplefilter("error")
    img_io.stack_states([[np.full((60, 60, 3), 0.5, np.float32)]] * 2, 112)  # 1.9x: quiet
