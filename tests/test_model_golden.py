"""The port is exact: VGGT's own PyTorch outputs (tests/fixtures/vggt_tiny, random weights,
fp32) are reproduced by converting `sd/*` and running our model with state tokens off."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from artsplat_jax.model import ModelConfig, apply, init
from artsplat_jax.model.weights import convert_state_dict, read_state_dict

FIX = Path(__file__).parent / "fixtures" / "vggt_tiny"
TOL = 1e-4


@pytest.mark.parametrize("patch_embed", ["conv", "dino"])
def test_vggt_tiny_golden(patch_embed):
  path = FIX / f"tiny_{patch_embed}.npz"
  z = np.load(path)
  cfg = ModelConfig.vggt_tiny_fixture(patch_embed)
  params, rep = convert_state_dict([read_state_dict(path)], cfg)
  assert rep.missing == [] and rep.unexpected == [] and rep.ignored == []
  # VGGT has no ArtSplat parts: only the joint head (kept at init) lacks a source.
  assert rep.missing_new and all(p.startswith("joint_head/") for p in rep.missing_new)

  # VGGT frames [1, S, 3, H, W] -> our [S_states, V=1, H, W, 3]: same frame order, frame 0 first.
  images = np.transpose(z["images"][0], (0, 2, 3, 1))[:, None]
  graphdef, _ = init(cfg, 0)
  # Eager on purpose: the op cache is shared by both variants (a jit compile costs more here).
  out = apply(graphdef, params, jnp.asarray(images), return_tokens=True)

  assert int(z["patch_start_idx"]) == cfg.num_special_tokens == 5
  for i in range(cfg.depth):
    np.testing.assert_allclose(np.asarray(out.tokens[i])[:, 0], z[f"agg/{i}"][0], atol=TOL, rtol=0)
  np.testing.assert_allclose(np.asarray(out.pose_enc)[:, 0], z["out/pose_enc"][0], atol=TOL, rtol=0)
  np.testing.assert_allclose(
    np.asarray(out.depth)[:, 0], z["out/depth"][0, ..., 0], atol=TOL, rtol=0
  )
  np.testing.assert_allclose(
    np.asarray(out.depth_conf)[:, 0], z["out/depth_conf"][0], atol=TOL, rtol=0
  )
  np.testing.assert_allclose(
    np.asarray(out.world_points)[:, 0], z["out/world_points"][0], atol=TOL, rtol=0
  )
  np.testing.assert_allclose(
    np.asarray(out.world_points_conf)[:, 0], z["out/world_points_conf"][0], atol=TOL, rtol=0
  )


def test_golden_is_sensitive_to_a_layout_error():
  """The comparison can fail: transposing one ConvTranspose kernel breaks depth parity."""
  path = FIX / "tiny_conv.npz"
  z = np.load(path)
  cfg = ModelConfig.vggt_tiny_fixture("conv")
  sd = dict(read_state_dict(path))
  w = sd["depth_head.resize_layers.1.weight"]
  sd["depth_head.resize_layers.1.weight"] = np.ascontiguousarray(np.swapaxes(w, 0, 1))
  params, _ = convert_state_dict([sd], cfg)
  images = np.transpose(z["images"][0], (0, 2, 3, 1))[:, None]
  graphdef, _ = init(cfg, 0)
  out = apply(graphdef, params, jnp.asarray(images))
  assert np.abs(np.asarray(out.depth)[:, 0] - z["out/depth"][0, ..., 0]).max() > 10 * TOL
