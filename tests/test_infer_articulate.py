"""Post-processing + articulation on synthetic predictions with a known door and drawer."""

import numpy as np
import pytest
from helpers.infer import DISP, PRI_AXIS, REV_AXIS, REV_PIVOT, THETA, rot, synthetic_preds

from artsplat_jax.infer.articulate_recon import articulate_to, part_targets
from artsplat_jax.infer.reconstruction import PostConfig, postprocess


@pytest.fixture(scope="module")
def recon():
  return postprocess(synthetic_preds(), PostConfig(voxel_size=None))


def _expected_move(points, part, value_from, value_to):
  if part == 1:
    return (
      (points - REV_PIVOT - [0, 0, 2]) @ rot(REV_AXIS, value_to - value_from).T
      + REV_PIVOT
      + [0, 0, 2]
    )
  if part == 2:
    return points + (value_to - value_from) * PRI_AXIS
  return points


def test_parts_found_with_exact_joints(recon):
  assert len(recon.parts) == 2
  by_type = {p.joint_type: p for p in recon.parts}
  np.testing.assert_allclose(by_type[1].values, THETA, atol=1e-6)
  np.testing.assert_allclose(by_type[2].values, DISP, atol=1e-6)
  np.testing.assert_allclose(by_type[1].axis, REV_AXIS, atol=1e-6)


def test_every_state_moves_to_state_a_and_b(recon):
  preds = synthetic_preds()
  label = preds["label"].reshape(-1)
  means0 = preds["gaussians"]["means"].reshape(-1, 3)
  state = np.repeat([0, 1], label.size // 2)
  gt_label = {p.index: p.joint_type for p in recon.parts}
  # voxel_size=None keeps the pixel order, so recon rows == pixels.
  assert recon.means.shape[0] == label.size
  np.testing.assert_array_equal([gt_label.get(k, 0) for k in recon.part], label)
  for t, target_state in ((0.0, 0), (1.0, 1)):
    out = articulate_to(recon, t)
    vals = {0: (0, 0), 1: THETA, 2: DISP}
    exp = np.stack(
      [
        _expected_move(means0[i], label[i], vals[label[i]][state[i]], vals[label[i]][target_state])
        for i in range(label.size)
      ]
    )
    np.testing.assert_allclose(out.means, exp, atol=2e-5)
    q = out.quats
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)


def test_absolute_targets_interpolation_and_extrapolation(recon):
  rev = next(p for p in recon.parts if p.joint_type == 1)
  tgt = part_targets(recon, 2.0)  # extrapolate one more state step
  np.testing.assert_allclose(tgt[rev.index - 1], THETA[1] + (THETA[1] - THETA[0]), atol=1e-6)
  tgt = part_targets(recon, {rev.index: 0.0})
  assert tgt[rev.index - 1] == 0.0
  out = articulate_to(recon, {rev.index: 0.0})
  door = recon.part == rev.index
  # Closed door lies in the base plate's plane z = 2.
  np.testing.assert_allclose(out.means[door, 2], 2.0, atol=1e-5)
  with pytest.raises(ValueError, match="parts"):
    articulate_to(recon, [0.1])
  with pytest.raises(ValueError, match="part 9"):
    articulate_to(recon, {9: 0.1})


def test_static_reconstruction_is_unchanged():
  preds = synthetic_preds(with_drawer=False)
  preds["joint_map"][..., :3] = [1.0, 0.0, 0.0]  # predictions say: nothing moves
  rec = postprocess(preds, PostConfig(voxel_size=None))
  assert rec.parts == [] and "static" in rec.message
  out = articulate_to(rec, 0.5)
  np.testing.assert_allclose(out.means, rec.means)


def test_voxel_merge_keeps_states_apart():
  rec = postprocess(synthetic_preds(), PostConfig(voxel_size=0.02))
  assert rec.num_gaussians < synthetic_preds()["label"].size
  assert set(np.unique(rec.state)) == {0, 1}
  assert len(rec.parts) == 2
