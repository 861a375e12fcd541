"""Background pixels stay out of the exported object: masks from the images against the
renderer's known masks, and the PLYs / URDF meshes of predictions that put the backdrop at a
depth (as a model does) hold only the object."""

import numpy as np
import pytest
from helpers.data import one_eval_example

from artsplat_jax.infer import background, export
from artsplat_jax.infer.oracle import oracle_predictions
from artsplat_jax.infer.reconstruction import PostConfig, postprocess


@pytest.fixture(scope="module")
def example(tmp_path_factory):
  return one_eval_example(
    tmp_path_factory.mktemp("bg") / "ds", size=56, seed=5, categories="cabinet"
  )


def test_masks_match_the_renderers_masks(example):
  # Target views from above see the backdrop through the open cabinet: enclosed backdrop is
  # kept by design (it cannot be told from a white part of the object), hence the lower IoU.
  for key, gt, min_iou in (
    ("images", example["mask"], 0.995),
    ("target_images", example["target_depth"] > 0, 0.95),
  ):
    m = background.foreground_masks(example[key])
    assert m.shape == gt.shape
    iou = (m & gt).sum() / (m | gt).sum()
    assert iou > min_iou, (key, iou)
    assert (~m & gt).sum() <= 0.002 * gt.sum()  # object pixels are (almost) never lost


def test_enclosed_backdrop_coloured_regions_stay_and_busy_borders_keep_everything():
  img = np.ones((1, 20, 20, 3), np.float32)
  img[0, 5:15, 5:15] = 0.3
  img[0, 8:12, 8:12] = 1.0  # white inside the object: not backdrop
  m = background.foreground_masks(img)[0]
  assert m[5:15, 5:15].all() and not m[:5].any() and not m[:, 15:].any()
  noisy = np.random.default_rng(0).uniform(size=(2, 20, 20, 3)).astype(np.float32)
  assert background.foreground_masks(noisy).all()
  with pytest.raises(ValueError, match=r"\[\.\.\., H, W, 3\]"):
    background.foreground_masks(np.zeros((4, 4)))


def _with_backdrop(example):
  """Oracle predictions where the backdrop pixels also get Gaussians on a wall behind the
  object (what a model predicts for them) and no `valid` mask."""
  preds = oracle_predictions(example)
  g = preds["gaussians"]
  mask = np.asarray(example["mask"])
  s_, v_, h_, w_ = mask.shape
  K = example["intrinsics"]
  ext = example["extrinsics"]
  j, i = np.meshgrid(np.arange(w_) + 0.5, np.arange(h_) + 0.5)
  means = g.means.copy()
  for s in range(s_):
    for v in range(v_):
      d = 1.5 * np.max(example["depth"][s, v])  # a wall behind the object
      pc = np.stack(
        [
          (j - K[s, v, 0, 2]) / K[s, v, 0, 0] * d,
          (i - K[s, v, 1, 2]) / K[s, v, 1, 1] * d,
          np.full_like(j, d),
        ],
        -1,
      )
      R, t = ext[s, v, :, :3], ext[s, v, :, 3]
      wall = (pc - t) @ R  # camera -> canonical
      means[s, v][~mask[s, v]] = wall[~mask[s, v]]
  preds["gaussians"] = g.replace(
    means=means.astype(np.float32),
    opacities=np.ones_like(g.opacities),
    scales=np.where(mask[..., None], g.scales, 0.01).astype(np.float32),
  )
  del preds["valid"]
  return preds


def test_exported_plys_and_meshes_hold_only_the_object(example, tmp_path):
  preds = _with_backdrop(example)
  mask = np.asarray(example["mask"])
  pts = np.asarray(example["points"])[mask]
  lo, hi = pts.min(0) - 0.02, pts.max(0) + 0.02
  inside = lambda p: ((p >= lo) & (p <= hi)).all(-1)  # noqa: E731
  cfg = PostConfig(voxel_size=None)
  # Without masks the wall is exported (the defect); with the image masks it is not.
  leaky = postprocess(preds, cfg)
  assert leaky.num_gaussians == mask.size and (~inside(leaky.means)).sum() > 0.3 * mask.size
  valid = background.foreground_masks(example["images"])
  rec = postprocess(dict(preds, valid=valid), cfg)
  assert rec.num_gaussians == valid.sum()
  assert abs(rec.num_gaussians - mask.sum()) <= 0.002 * mask.sum()
  written = export.export_all(tmp_path, rec, gifs=False)
  for s in range(rec.num_states):
    g = export.read_ply(written[f"ply_state{s}"])
    assert g.means.shape[0] == rec.num_gaussians
    assert inside(g.means).mean() > 0.999
  # The URDF's link meshes (made by part_meshes, here in the canonical frame at q = 0).
  for k, mesh in enumerate(export.part_meshes(rec)):
    assert len(mesh.vertices) and inside(np.asarray(mesh.vertices)).mean() > 0.99, k


def test_the_model_path_makes_gaussians_only_from_object_pixels(example):
  from artsplat_jax import model as model_lib
  from artsplat_jax.infer import predict as P

  cfg = model_lib.ModelConfig.tiny(img_size=56)
  graphdef, params = model_lib.init(cfg, 3)
  m = P.LoadedModel(cfg=cfg, graphdef=graphdef, params=params, path=None)
  post = PostConfig(voxel_size=None, min_opacity=0.0)
  images = example["images"]
  rec, preds = P.reconstruct_images(m, images, post)
  fg = background.foreground_masks(images)
  finite = np.isfinite(np.asarray(preds.gaussians.means)).all(-1)
  assert rec.num_gaussians == (fg & finite).sum() < 0.5 * fg.size
  full, _ = P.reconstruct_images(m, images, post, remove_background=False)
  assert full.num_gaussians == finite.sum()
  own = np.zeros(fg.shape, bool)
  own[:, :, :10, :10] = True
  assert P.reconstruct_images(m, images, post, masks=own)[0].num_gaussians == (own & finite).sum()
  with pytest.raises(ValueError, match="masks must be"):
    P.reconstruct_images(m, images, post, masks=own[0])
