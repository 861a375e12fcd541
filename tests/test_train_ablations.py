"""The ablation configs (configs/ablation_*.py) and the probe that runs them
(benchmarks/ablations.py) switch off exactly what their names say, and nothing else."""

import importlib
import importlib.util

import pytest
from helpers.train import ROOT

from artsplat_jax.train import loop


def _probe():
  spec = importlib.util.spec_from_file_location("ablations", ROOT / "benchmarks" / "ablations.py")
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return mod


class _Args:
  size, views, fit, heldout, lr, data_seed, stage1, stage2 = 56, 4, 8, 8, 1e-3, 0, 300, 100


EXPECT = {  # variant -> (use_state_tokens, use_csa, joint_head_mode, rgb in stage 1)
  "full": (True, True, "dual", False),
  "no_csa": (True, False, "dual", False),
  "no_state_token": (False, False, "dual", False),
  "single_branch": (True, True, "single", False),
  "single_stage": (True, True, "dual", True),
}


@pytest.mark.parametrize("variant", sorted(EXPECT))
def test_probe_config_switches_off_only_its_part(variant):
  abl = _probe()
  assert set(abl.VARIANTS) == set(EXPECT)
  c = abl.probe_config(variant, _Args, seed=0, rgb=variant == "single_stage")
  m = loop.model_config(c)
  st, csa, mode, rgb = EXPECT[variant]
  assert (m.use_state_tokens, m.use_csa, m.joint_head_mode) == (st, csa, mode)
  assert m.img_size == 56 and c.data.height == 56 and c.data.views == 4
  assert (c.loss.weights.rgb > 0) == rgb and c.loss.rgb.lpips_weight == 0.0
  # everything else is the full tiny model
  full = loop.model_config(abl.probe_config("full", _Args, seed=0, rgb=False))
  assert (m.embed_dim, m.depth, m.dpt_features) == (full.embed_dim, full.depth, full.dpt_features)


@pytest.mark.parametrize(
  "name", ["ablation_no_csa", "ablation_no_state_token", "ablation_single_branch"]
)
def test_architecture_ablations_have_both_stages(name):
  mod = importlib.import_module(f"configs.{name}")
  s1, s2 = mod.get_config(), mod.get_config("stage2")
  assert s1.loss.weights.rgb == 0.0 and s2.loss.weights.rgb > 0
  assert dict(s1.model.overrides) == dict(s2.model.overrides)
  with pytest.raises(ValueError, match="stage1' or 'stage2"):
    mod.get_config("stage3")


def test_single_stage_trains_as_long_as_both_stages():
  from configs import ablation_single_stage, tiny_stage1, tiny_stage2

  c = ablation_single_stage.get_config()
  assert (
    c.total_steps == tiny_stage1.get_config().total_steps + tiny_stage2.get_config().total_steps
  )
  assert c.optim.total_steps == c.total_steps and c.loss.weights.rgb == 1.0


def test_table_reports_fit_and_heldout():
  abl = _probe()
  r = dict(
    variant="full",
    fit={k: 1.0 for k, _, _ in abl.COLUMNS},
    heldout={k: 2.0 for k, _, _ in abl.COLUMNS},
  )
  t = abl.table([r], ["full", "no_csa"])
  assert "| full |" in t and "no_csa" not in t and "1.000 / 2.000" in t
  r2 = dict(r, fit={k: 3.0 for k, _, _ in abl.COLUMNS})
  t2 = abl.table([r, r2], ["full"])
  assert "2.000±1.414 / 2.000±0.000" in t2 and t2.rstrip().endswith("| 2 |")
