"""Post-processing knobs by name (`infer.post_options`): defaults are PostConfig's, settings
reach PostConfig and its PartConfig, bad keys and values are refused by name."""

import dataclasses

import pytest

from artsplat_jax.infer.oracle import ORACLE_POST
from artsplat_jax.infer.parts import PartConfig
from artsplat_jax.infer.post_options import parse_settings, post_config, post_keys
from artsplat_jax.infer.reconstruction import PostConfig


def test_no_settings_is_the_default_config():
  assert post_config() == PostConfig()
  assert post_config({}, ORACLE_POST) == ORACLE_POST
  keys = post_keys()
  # every field of both dataclasses is reachable, nested ones dotted
  assert {f.name for f in dataclasses.fields(PartConfig)} == {
    k.split(".", 1)[1] for k in keys if k.startswith("parts.")
  }
  assert {"voxel_size", "min_opacity", "conf_quantile"} <= set(keys) and "parts" not in keys
  assert keys["voxel_size"] == PostConfig().voxel_size
  assert keys["parts.min_part_size"] == PartConfig().min_part_size


def test_settings_reach_both_levels_and_keep_the_rest():
  cfg = post_config(
    parse_settings(["voxel_size=none", "parts.min_part_size=10", "parts.split_gap=1e-3"]),
    ORACLE_POST,
  )
  assert cfg.voxel_size is None and cfg.min_opacity == ORACLE_POST.min_opacity
  assert cfg.parts.min_part_size == 10 and isinstance(cfg.parts.min_part_size, int)
  assert cfg.parts.split_gap == 1e-3
  # untouched knobs keep the base's (here the oracle's non-default) values
  assert cfg.parts.split_gap_rad == ORACLE_POST.parts.split_gap_rad != PartConfig().split_gap_rad
  nested = post_config({"conf_quantile": 0.5, "parts": {"seed": 3}})
  assert nested.conf_quantile == 0.5 and nested.parts.seed == 3
  assert post_config(parse_settings(["min_opacity=1", "min_opacity=0.25"])).min_opacity == 0.25


@pytest.mark.parametrize(
  "settings, match",
  [
    ({"voxel": 0.1}, "unknown post-processing key.*voxel.*known: voxel_size"),
    ({"parts.nope": 1}, "unknown post-processing key.*parts.nope"),
    ({"parts.min_part_size": "2.5"}, "parts.min_part_size takes a int"),
    ({"min_opacity": "none"}, "cannot read 'none'"),
    ({"min_opacity": None}, "min_opacity cannot be None"),
    ({"conf_quantile": "lots"}, "cannot read 'lots'"),
  ],
)
def test_bad_settings_are_refused_by_name(settings, match):
  with pytest.raises(ValueError, match=match):
    post_config(settings)


def test_items_need_an_equals_sign():
  with pytest.raises(ValueError, match="expected KEY=VALUE"):
    parse_settings(["voxel_size"])
