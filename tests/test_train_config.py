"""Configs: every experiment file builds a valid ModelConfig; a misspelled key, a missing
dataset or a bad model override fails fast with a message saying what."""

import dataclasses
import importlib
import subprocess
import sys

import ml_collections
import pytest
from helpers.train import ROOT, smoke_config

from artsplat_jax.train import loop

CONFIGS = sorted(
  p.stem for p in (ROOT / "configs").glob("*.py") if p.stem not in ("__init__", "common")
)


@pytest.mark.parametrize("name", CONFIGS)
def test_config_builds_model_config(name):
  mod = importlib.import_module(f"configs.{name}")
  assert mod.__doc__ and "python train.py" in mod.__doc__, "docstring must give the command"
  c = mod.get_config()
  mcfg = loop.model_config(c)
  assert c.data.height % mcfg.patch_size == 0
  assert c.optim.total_steps == c.total_steps
  assert set(c.loss.weights.keys()) == {
    "pose",
    "pose_object",
    "pose_bins",
    "pose_bins_rel",
    "depth",
    "joint",
    "consist",
    "smooth",
    "points",
    "rgb",
  }


def test_paper_hyperparameters_in_full_configs():
  from configs import full_stage1, full_stage2

  c1, c2 = full_stage1.get_config(), full_stage2.get_config()
  o = c1.optim
  assert (o.lr, o.end_lr, o.warmup_steps, o.b1, o.b2, o.weight_decay, o.clip_norm) == (
    1e-4,
    1e-5,
    1000,
    0.9,
    0.95,
    0.05,
    0.5,
  )
  assert o.lr_mult["lora"] == 0.1
  w = c1.loss.weights
  assert (w.pose, w.depth, w.joint, w.consist, w.smooth, w.rgb) == (3, 3, 5, 0.5, 0.1, 0)
  # the from-scratch auxiliaries and curricula (issue 13) stay off at paper scale
  for c in (c1, c2):
    assert c.loss.weights.points == 0.0 and c.loss.weights.pose_object == 0.0
    assert c.loss.weights.pose_bins == 0.0 and c.loss.weights.pose_bins_rel == 0.0
    m = loop.model_config(c)
    assert not m.camera_object_frame and m.camera_view_bins == () and m.patch_embed == "dino"
    assert not m.camera_view_bins_relative and c.train.init_fresh == ()
    assert c.data.view_curriculum is None and c.data.max_joints is None
    assert c.data.mixed_type_repeat == 1
    assert not loop.model_config(c).use_point_head
  assert c2.loss.weights.rgb == 1.0 and c2.loss.rgb.lpips_weight == 0.1
  assert (c1.total_steps, c2.total_steps) == (80_000, 40_000)
  assert loop.model_config(c1).dtype == "bfloat16"
  assert "lora" in loop.model_config(c1).trainable_groups
  assert "aggregator" not in loop.model_config(c1).trainable_groups


def test_misspelled_key_fails_at_the_command_line(tmp_path):
  out = subprocess.run(
    [
      sys.executable,
      str(ROOT / "train.py"),
      f"--config={ROOT / 'configs/smoke.py'}",
      f"--workdir={tmp_path}",
      "--config.optim.lrr=1.0",
    ],
    capture_output=True,
    text=True,
    timeout=120,
    env={"JAX_PLATFORMS": "cpu", "PATH": "/usr/bin:/bin"},
  )
  assert out.returncode != 0
  assert "lrr" in out.stderr


def test_missing_dataset_is_a_clear_error(tmp_path):
  c = smoke_config()
  c.data.kind = "store"
  c.data.root = str(tmp_path / "no_such_dataset")
  with pytest.raises(FileNotFoundError, match="no_such_dataset"):
    loop.run(c, tmp_path / "w")
  c.data.kind = "synthetik"
  with pytest.raises(ValueError, match="synthetik"):
    from artsplat_jax.train import data as data_lib

    data_lib.make_iterator(c.data, "train", process_index=0, process_count=1)


def test_bad_model_override():
  c = smoke_config()
  c.model.overrides.embed_dimm = 3
  with pytest.raises(ValueError, match="embed_dimm"):
    loop.model_config(c)
  c = smoke_config()
  c.model.preset = "huge"
  with pytest.raises(ValueError, match="huge"):
    loop.model_config(c)


def test_every_data_key_reaches_the_pipeline_by_one_mapping():
  from artsplat_jax.data.pipeline import PipelineConfig
  from artsplat_jax.train import data as data_lib
  from configs.common import base_config

  c = base_config().data
  fields = {f.name for f in dataclasses.fields(PipelineConfig)}
  for key in c:
    assert key in data_lib.TRAINER_ONLY or data_lib.CONFIG_TO_PIPELINE.get(key, key) in fields, key
  assert set(data_lib.CONFIG_TO_PIPELINE.values()) <= fields
  c.states, c.views, c.num_threads, c.prefetch, c.height, c.downsample = 3, 5, 7, 9, 84, 2
  p = data_lib.pipeline_config(c, split="val", batch_size=1)
  assert (p.num_states, p.num_views, p.read_threads, p.prefetch_buffer_size) == (3, 5, 7, 9)
  assert (p.image_size, p.downsample, p.split, p.batch_size) == (84, 2, "val", 1)
  assert p.max_parts == c.max_parts and p.num_workers == c.num_workers and p.root == c.root
  # a data key no side knows is refused instead of silently dropped
  extra = ml_collections.ConfigDict(dict(c.to_dict(), colour_jitter=0.1))
  with pytest.raises(ValueError, match="colour_jitter reaches no PipelineConfig field"):
    data_lib.pipeline_config(extra)


def test_config_spec_loads_what_train_py_would(tmp_path):
  """config_spec.load_config reads "file.py[:arg]" and "module[:arg]" as train.py's --config
  does (no ':' -> the file's default), and names the spec in its errors."""
  from artsplat_jax.train.config_spec import load_config
  from configs import tiny_long

  want = tiny_long.get_config("render+viewjoints")
  by_file = load_config(str(ROOT / "configs" / "tiny_long.py") + ":render+viewjoints")
  by_module = load_config("tiny_long:render+viewjoints")
  assert by_file.to_dict() == want.to_dict() == by_module.to_dict()
  assert load_config("tiny_long").to_dict() == tiny_long.get_config().to_dict()
  assert load_config("tiny_long").to_dict() != want.to_dict()  # the argument does reach it
  with pytest.raises(FileNotFoundError, match="nope.py"):
    load_config(str(tmp_path / "nope.py") + ":x")
  with pytest.raises(ModuleNotFoundError, match="configs.nope"):
    load_config("nope:x")
  (tmp_path / "empty.py").write_text("X = 1\n")
  with pytest.raises(ValueError, match="get_config"):
    load_config(str(tmp_path / "empty.py"))
