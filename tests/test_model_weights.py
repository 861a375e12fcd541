"""Weight import: safetensors (bf16, AnySplat's encoder.* prefix) without torch, reports of
missing / unexpected keys, orbax round trip, and the CLI."""

import dataclasses
import json
import struct
from pathlib import Path

import ml_dtypes
import numpy as np
import pytest

from artsplat_jax.model import ModelConfig, flat_params
from artsplat_jax.model.weights import (
  convert_state_dict,
  load_params,
  main,
  read_safetensors,
  read_state_dict,
)

FIX = Path(__file__).parent / "fixtures" / "vggt_tiny" / "tiny_conv.npz"
CFG = ModelConfig.vggt_tiny_fixture("conv")


def _write_safetensors(path, tensors):
  """Minimal writer of the safetensors format (8-byte header length, JSON header, raw data)."""
  codes = {np.dtype(np.float32): "F32", np.dtype(ml_dtypes.bfloat16): "BF16"}
  header, blobs, off = {}, [], 0
  for k, v in tensors.items():
    b = np.ascontiguousarray(v).tobytes()
    header[k] = {
      "dtype": codes[v.dtype],
      "shape": list(v.shape),
      "data_offsets": [off, off + len(b)],
    }
    blobs.append(b)
    off += len(b)
  h = json.dumps(header).encode()
  with open(path, "wb") as f:
    f.write(struct.pack("<Q", len(h)) + h + b"".join(blobs))


def test_read_safetensors_matches_library(tmp_path):
  safetensors_numpy = pytest.importorskip("safetensors.numpy")
  t = {"a.weight": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.ones((4,), np.float32)}
  safetensors_numpy.save_file(t, str(tmp_path / "x.safetensors"))
  got = read_safetensors(tmp_path / "x.safetensors")
  assert set(got) == set(t)
  for k in t:
    np.testing.assert_array_equal(got[k], t[k])


def test_anysplat_style_bf16_prefixed(tmp_path):
  sd = read_state_dict(FIX)
  # AnySplat layout: encoder.* prefix, aggregator in bf16, heads fp32; plus a distill copy and a
  # tensor we have no home for.
  t = {}
  for k, v in sd.items():
    v = v.astype(ml_dtypes.bfloat16) if k.startswith("aggregator.") else v.astype(np.float32)
    t["encoder." + k] = v
  t["encoder.distill_camera_head.embed_pose.bias"] = sd["camera_head.embed_pose.bias"]
  t["encoder.something_new.weight"] = np.zeros((3,), np.float32)
  _write_safetensors(tmp_path / "anysplat.safetensors", t)
  src = read_safetensors(tmp_path / "anysplat.safetensors")
  assert src["encoder.aggregator.camera_token"].dtype == ml_dtypes.bfloat16
  params, rep = convert_state_dict([src], CFG)
  assert rep.missing == []
  assert rep.unexpected == ["encoder.something_new.weight"]
  assert rep.ignored == ["encoder.distill_camera_head.embed_pose.bias"]
  flat = flat_params(params)
  # bf16 source -> fp32 params equal to the bf16-rounded values; Linear transposed.
  w = sd["aggregator.frame_blocks.0.attn.qkv.weight"]
  got = np.asarray(flat["aggregator/frame_blocks/0/attn/qkv/weight"])
  assert got.dtype == np.float32 and got.shape == w.T.shape
  np.testing.assert_array_equal(got, w.astype(ml_dtypes.bfloat16).astype(np.float32).T)
  # Conv [O, I, kh, kw] -> [kh, kw, I, O]; ConvTranspose [I, O, kh, kw] -> [I, kh, kw, O].
  c = sd["depth_head.scratch.layer1_rn.weight"]
  np.testing.assert_array_equal(
    np.asarray(flat["depth_head/scratch/layer1_rn/weight"]), np.transpose(c, (2, 3, 1, 0))
  )
  ct = sd["depth_head.resize_layers.0.weight"]
  np.testing.assert_array_equal(
    np.asarray(flat["depth_head/resize_layers/0/weight"]), np.transpose(ct, (0, 2, 3, 1))
  )


def test_missing_and_shape_errors():
  sd = dict(read_state_dict(FIX))
  sd.pop("camera_head.embed_pose.bias")
  _, rep = convert_state_dict([sd], CFG)
  assert rep.missing == ["camera_head/embed_pose/bias"]
  sd["camera_head.embed_pose.bias"] = np.zeros((5,), np.float32)
  with pytest.raises(ValueError, match="camera_head.embed_pose.bias"):
    convert_state_dict([sd], CFG)


def test_orbax_round_trip_and_cli(tmp_path):
  cfg_file = tmp_path / "cfg.json"
  cfg_file.write_text(json.dumps(dataclasses.asdict(CFG)))
  rc = main(["--input", str(FIX), "--output", str(tmp_path / "ckpt"), "--config", str(cfg_file)])
  assert rc == 0
  graphdef, params = load_params(tmp_path / "ckpt")
  ref, _ = convert_state_dict([read_state_dict(FIX)], CFG)
  a, b = flat_params(params), flat_params(ref)
  assert a.keys() == b.keys()
  for k in a:  # converted tensors and the new parts' (seed-0) init both survive the round trip
    np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]))
  # A source lacking pretrained tensors is refused unless --allow-missing.
  sd = dict(read_state_dict(FIX))
  sd.pop("depth_head.norm.bias")
  np.savez(tmp_path / "partial.npz", **{"sd/" + k: v for k, v in sd.items()})
  assert (
    main(
      [
        "--input",
        str(tmp_path / "partial.npz"),
        "--output",
        str(tmp_path / "c2"),
        "--config",
        str(cfg_file),
      ]
    )
    == 2
  )
