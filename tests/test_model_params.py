"""Full-config structure without memory (jax.eval_shape): output shapes, parameter counts per
group (the VGGT/AnySplat part = 1,190,736,456), manifest coverage, LoRA placement, groups."""

import dataclasses
import json
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

from artsplat_jax.model import (
  ALL_GROUPS,
  ModelConfig,
  abstract_init,
  apply,
  count_by_group,
  flat_params,
  init,
  param_groups,
  trainable_mask,
)
from artsplat_jax.model.weights import manifest_coverage

FIX = Path(__file__).parent / "fixtures" / "model"
FULL = ModelConfig.full(use_point_head=True)  # VGGT's point head too, so both manifests land


def _manifest(name):
  sd = json.loads((FIX / name).read_text())["state_dict"]
  return {k: (v["shape"] if isinstance(v, dict) else v) for k, v in sd.items()}


def test_full_counts_per_group():
  _, shapes = abstract_init(ModelConfig.full())
  c = count_by_group(shapes, ModelConfig.full())
  # Reference §1/§7.1 counts (VGGT's aggregator = our aggregator + DINO groups).
  assert c["aggregator"] + c["dino"] == 909_112_320
  assert c["dino"] == 304_372_736
  assert c["camera"] == 216_174_610
  assert c["depth"] == 32_654_562
  assert c["gaussian"] == 32_794_964
  vggt_anysplat = c["aggregator"] + c["dino"] + c["camera"] + c["depth"] + c["gaussian"]
  assert vggt_anysplat == 1_190_736_456
  # LoRA r16 on qkv (1024->3072) and proj (1024->1024) of 24 frame + 24 global blocks.
  assert c["lora"] == 48 * (16 * (1024 + 3072) + 16 * (1024 + 1024))
  assert c["state_tokens"] == 8 * 1024
  assert c["csa"] > 0 and c["joint"] > 0
  print({k: f"{v:,}" for k, v in c.items()})


def test_full_output_shapes_eval_shape():
  cfg = ModelConfig.full()
  graphdef, shapes = abstract_init(cfg)
  x = jax.ShapeDtypeStruct((2, 4, 448, 448, 3), jnp.float32)
  out = jax.eval_shape(lambda p, im: apply(graphdef, p, im), shapes, x)
  S, V, H, W = 2, 4, 448, 448
  assert out.pose_enc.shape == (S, V, 9) and out.pose_enc_list.shape == (4, S, V, 9)
  assert out.extrinsics.shape == (S, V, 3, 4) and out.intrinsics.shape == (S, V, 3, 3)
  assert out.depth.shape == out.depth_conf.shape == out.merge_conf.shape == (S, V, H, W)
  assert out.points.shape == (S, V, H, W, 3) and out.gaussians_raw.shape == (S, V, H, W, 83)
  assert out.gaussians.sh.shape == (S, V, H, W, 25, 3) and out.gaussians.quats.shape[-1] == 4
  assert out.joint_map.shape == (S, V, H, W, 11)
  assert all(l.dtype == jnp.float32 for l in jax.tree.leaves(out))


@pytest.mark.parametrize("name", ["vggt_param_manifest.json", "anysplat_param_manifest.json"])
def test_manifest_maps_onto_params(name):
  m = _manifest(name)
  mapped, unexpected, mismatch, missing = manifest_coverage(m, FULL)
  assert unexpected == [] and mismatch == []
  assert len(mapped) == len(m)
  # What this manifest lacks is exactly the other checkpoint's head.
  lacking = {p.split("/")[0] for p in missing}
  assert lacking == ({"gaussian_param_head"} if name.startswith("vggt") else {"point_head"})


def test_manifests_together_leave_only_new_parts():
  both = {**_manifest("vggt_param_manifest.json"), **_manifest("anysplat_param_manifest.json")}
  _, _, _, missing = manifest_coverage(both, FULL)
  assert missing == []
  _, shapes = abstract_init(FULL)
  new = [p for p in flat_params(shapes) if re.search(r"^(csa|joint_head)/|state_token|lora_", p)]
  assert new  # ArtSplat's parts exist and are the only ones without a pretrained source


@pytest.mark.parametrize(
  "cfg",
  [ModelConfig.full(), ModelConfig.full(lora_dino=True), ModelConfig.tiny(lora_rank=4)],
  ids=["full", "lora_dino", "tiny"],
)
def test_every_param_in_exactly_one_group(cfg):
  _, shapes = abstract_init(cfg)
  groups = param_groups(shapes, cfg)
  names = jax.tree.leaves(groups)
  assert len(names) == len(jax.tree.leaves(shapes)) and set(names) <= set(ALL_GROUPS)
  flat = dict(zip(flat_params(shapes), names))
  for path, g in flat.items():
    if re.search(r"/lora_[ab]$", path):
      assert g == "lora"
      # LoRA only on attention qkv/proj of the aggregator (DINO blocks behind the switch).
      assert re.search(
        r"^aggregator/(frame_blocks|global_blocks|patch_embed/blocks)/\d+/attn/"
        r"(qkv|proj)/lora_[ab]$",
        path,
      ), path
      if "patch_embed" in path:
        assert cfg.lora_dino
  lora_layers = {p.rsplit("/", 1)[0] for p in flat if p.endswith("lora_a")}
  n_blocks = 2 * cfg.depth + (cfg.dino_depth if cfg.lora_dino and cfg.patch_embed == "dino" else 0)
  assert len(lora_layers) == (2 * n_blocks if cfg.lora_rank else 0)
  mask = jax.tree.leaves(trainable_mask(shapes, cfg))
  assert any(mask) and (not all(mask) or set(cfg.trainable_groups) == set(ALL_GROUPS))


def test_overlapping_or_missing_rule_raises():
  cfg = ModelConfig.tiny()
  _, shapes = abstract_init(cfg)
  overlap = dataclasses.replace(
    cfg, group_rules=cfg.group_rules + (("extra", r"^camera_head/"),), trainable_groups=()
  )
  with pytest.raises(ValueError, match="matches groups"):
    param_groups(shapes, overlap)
  gap = dataclasses.replace(cfg, group_rules=cfg.group_rules[:-1], trainable_groups=())
  with pytest.raises(ValueError, match=r"joint_head.*matches groups \[\]"):
    param_groups(shapes, gap)


def test_config_from_dict_and_errors():
  cfg = ModelConfig(**{**dataclasses.asdict(ModelConfig.tiny()), "dpt_out_channels": [8, 8, 8, 8]})
  assert cfg.dpt_out_channels == (8, 8, 8, 8) and hash(cfg)
  with pytest.raises(ValueError, match="num_heads"):
    ModelConfig.tiny(num_heads=3)
  with pytest.raises(ValueError, match="intermediate_layer_idx"):
    ModelConfig.tiny(intermediate_layer_idx=(0, 1, 2, 9))
  with pytest.raises(ValueError, match="use_csa needs use_state_tokens"):
    ModelConfig.tiny(use_state_tokens=False)


def test_tiny_init_matches_abstract():
  cfg = ModelConfig.tiny()
  _, params = init(cfg, 0)
  _, shapes = abstract_init(cfg)
  a = {k: (v.shape, v.dtype) for k, v in flat_params(params).items()}
  b = {k: (v.shape, v.dtype) for k, v in flat_params(shapes).items()}
  assert a == b
  _, p1 = init(cfg, 1)
  assert any(
    float(jnp.abs(x - y).max()) > 0 for x, y in zip(jax.tree.leaves(params), jax.tree.leaves(p1))
  )
