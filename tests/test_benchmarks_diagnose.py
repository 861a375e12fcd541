"""benchmarks/tiny_diagnose.py on the case it exists for: the bundled 56² model (token-read
viewpoint bins, so its frames must be box-filtered first) on a 112² eval-layout object."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from helpers.data import one_eval_example

from artsplat_jax.infer import predict as P

ROOT = Path(__file__).resolve().parents[1]


def _diagnose():
  spec = importlib.util.spec_from_file_location(
    "tiny_diagnose", ROOT / "benchmarks" / "tiny_diagnose.py"
  )
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return mod


@pytest.fixture(scope="module")
def cabinet(tmp_path_factory):
  return one_eval_example(
    tmp_path_factory.mktemp("diag") / "ds", size=112, seed=5, categories="cabinet"
  )


def test_diagnose_runs_a_downsampled_model_and_orders_its_columns(cabinet):
  model = P.load_model(None)
  assert P.fit_to_model(cabinet["images"], model.cfg)[2] == 2  # the case that crashed before
  out = _diagnose().diagnose_object(model, cabinet)
  keys = [k for k in out if k != "name"]
  assert all(np.isfinite(out[k]) for k in keys), out
  assert out["rot_err_identity_deg"] > 30.0 and 0.5 < out["depth_scale"] < 2.0
  # GT geometry cannot be worse than nothing, and the oracle's discs (GT geometry, input
  # colours) beat the model's own splats on the same GT geometry
  assert out["psnr_discs"] > out["psnr_gt_geo"] > out["psnr_white"], out
