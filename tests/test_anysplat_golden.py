"""The Gaussian head is AnySplat's, number for number: AnySplat's own PyTorch Gaussian head
(tests/fixtures/anysplat_tiny, code at 57937e4, random weights, fp32; see its SOURCE.md) is
reproduced by converting `sd/*` and running our head on the same aggregator tokens and images,
stage by stage, and its activation (UnifiedGaussianAdapter) by `GaussianHead.outputs`, the
function the model itself calls."""

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from artsplat_jax.model import ModelConfig, init
from artsplat_jax.model.heads.gaussian import activate_gaussians
from artsplat_jax.model.weights import convert_state_dict, read_state_dict
from artsplat_jax.splat.projection import covariance_3d

FIX = Path(__file__).parent / "fixtures" / "anysplat_tiny" / "anysplat_gs_tiny.npz"
TOL = 1e-5  # head outputs and stages are O(0.1-1); the port agrees to < 1e-6 (fp32)
HEAD = "gaussian_param_head/"


@pytest.fixture(scope="module")
def golden():
  z = np.load(FIX)
  return {k: z[k] for k in z.files}


def _head(sd, cfg):
  params, rep = convert_state_dict([sd], cfg)
  graphdef, _ = init(cfg, 0)
  return nnx.merge(graphdef, params).gaussian_param_head, rep


def _run_head(head, z):
  """Our head on the fixture's inputs -> (raw [S, H, W, 84], stages), channels last."""
  assert list(z["intermediate_layer_idx"]) == [0, 1, 2, 3]
  tokens = {i: jnp.asarray(z[f"agg/{i}"][0]) for i in range(4)}  # [S, P, 128]
  images = jnp.asarray(np.transpose(z["images"][0], (0, 2, 3, 1)))  # [S, H, W, 3]
  return head(tokens, images, int(z["patch_start_idx"]), return_stages=True)


def _chw(x):
  return np.transpose(np.asarray(x), (0, 3, 1, 2))


def test_converter_loads_every_head_tensor(golden):
  sd = {k[3:]: v for k, v in golden.items() if k.startswith("sd/")}
  assert len(sd) == 64 and all(k.startswith("encoder.gaussian_param_head.") for k in sd)
  cfg = ModelConfig.anysplat_tiny_fixture()
  _, rep = _head(sd, cfg)
  assert rep.unexpected == [] and rep.ignored == []
  heads = {p for p in rep.loaded if p.startswith(HEAD)}
  assert len(heads) == len(rep.loaded) == 64
  # Every parameter of our Gaussian head got a source; what is missing lies outside it.
  assert not [p for p in rep.missing + rep.missing_new if p.startswith(HEAD)]
  # The same 64 names as the full-size AnySplat checkpoint's head (manifest).
  manifest = json.loads((FIX.parent.parent / "model" / "anysplat_param_manifest.json").read_text())[
    "state_dict"
  ]
  full = {k for k in manifest if k.startswith("encoder.gaussian_param_head.")}
  assert set(sd) == full


def test_head_reproduces_raw_output_and_every_stage(golden):
  z = golden
  head, _ = _head(read_state_dict(FIX), ModelConfig.anysplat_tiny_fixture())
  raw, stages = _run_head(head, z)
  for j in range(4):
    np.testing.assert_allclose(
      _chw(stages[f"reassemble/{j}"]),
      z[f"stage/reassemble/{j}"],
      atol=TOL,
      rtol=0,
      err_msg=f"reassemble/{j}",
    )
  for name in ("fused", "merger", "pre_conv2"):
    np.testing.assert_allclose(
      _chw(stages[name]), z[f"stage/{name}"], atol=TOL, rtol=0, err_msg=name
    )
  np.testing.assert_allclose(_chw(raw), z["out/raw"][0], atol=TOL, rtol=0)
  out = head.outputs(raw)
  np.testing.assert_allclose(np.asarray(out.merge_conf), z["out/merge_conf"][0], atol=TOL, rtol=0)
  assert out.raw.shape[-1] == 83


def _compare_activated(g, ref_prefix, z, rows):
  """Our activated Gaussians (dict of flat [M, ...] arrays) against AnySplat's `act/*` /
  `probe/*` (AnySplat: rotations xyzw, harmonics [M, 3, 25]); scales and covariances are
  ~1e-3 / ~1e-6, so relatively."""
  ref = {
    k: z[f"{ref_prefix}/{k}"]
    for k in ("opacities", "scales", "rotations", "harmonics", "covariances")
  }
  if ref_prefix == "act":  # act/* carry a leading batch of 1
    ref = {k: v[0] for k, v in ref.items()}
  sel = lambda a: np.asarray(a)[rows]
  np.testing.assert_allclose(sel(g["opacities"]), ref["opacities"], atol=1e-6, rtol=0)
  np.testing.assert_allclose(sel(g["scales"]), ref["scales"], rtol=1e-5, atol=0)
  quats = sel(g["quats"])  # wxyz
  np.testing.assert_allclose(quats[:, [1, 2, 3, 0]], ref["rotations"], atol=1e-6, rtol=0)
  np.testing.assert_allclose(np.swapaxes(sel(g["sh"]), -1, -2), ref["harmonics"], atol=1e-6, rtol=0)
  cov = np.asarray(covariance_3d(jnp.asarray(quats), jnp.asarray(sel(g["scales"]))))
  err = np.linalg.norm(cov - ref["covariances"], axis=(-2, -1))
  assert float(np.max(err / np.linalg.norm(ref["covariances"], axis=(-2, -1)))) < 1e-5


def test_activation_reproduces_anysplat_adapter(golden):
  """act/*: the adapter on out/raw (every 5th pixel stored, `act/pixel_index`)."""
  z = golden
  head, _ = _head(read_state_dict(FIX), ModelConfig.anysplat_tiny_fixture())
  raw = jnp.asarray(np.transpose(z["out/raw"][0], (0, 2, 3, 1)))  # [S, H, W, 84]
  out = head.outputs(raw)
  flat = {k: np.asarray(v).reshape((-1,) + v.shape[3:]) for k, v in out.gaussians.items()}
  rows = z["act/pixel_index"]
  assert flat["opacities"].shape[0] == 2 * 56 * 70 and rows.shape == (1568,)
  _compare_activated(flat, "act", z, rows)


def test_activation_reproduces_the_probe_with_clamps_and_a_zero_quaternion(golden):
  """probe/*: large logits (opacity saturates), scales hitting the 0.3 clamp, a zero
  quaternion in row 0."""
  z = golden
  g = activate_gaussians(jnp.asarray(z["probe/raw"]), 4)
  assert float(np.max(np.asarray(g["scales"]))) == pytest.approx(0.3)
  _compare_activated(g, "probe", z, np.arange(96))


def test_golden_is_sensitive_to_a_layout_error(golden):
  """The comparison can fail: the input merger's 7x7 kernel with kh and kw swapped (same
  shape) breaks the raw-output parity."""
  sd = dict(read_state_dict(FIX))
  name = "encoder.gaussian_param_head.input_merger.0.weight"
  sd[name] = np.ascontiguousarray(np.swapaxes(sd[name], 2, 3))
  head, _ = _head(sd, ModelConfig.anysplat_tiny_fixture())
  raw, _ = _run_head(head, golden)
  assert np.abs(_chw(raw) - golden["out/raw"][0]).max() > 10 * TOL
