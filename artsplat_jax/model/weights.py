"""Import VGGT / AnySplat PyTorch state dicts into ArtSplat params (saved by
`model.checkpoint_formats.save_params`, re-exported here with `load_params` / `load_config`).

Names: our parameter paths equal the PyTorch state-dict names with '.' -> '/' (the modules are
built that way), after stripping AnySplat's `encoder.` prefix. Layouts are converted by the type
of the module that owns the tensor: Linear [out, in] -> [in, out]; Conv2d [out, in, kh, kw] ->
[kh, kw, in, out]; ConvTranspose2d [in, out, kh, kw] -> [in, kh, kw, out]; everything else
(tokens, pos_embed, norms, LayerScale) keeps its shape. Values are cast to the param dtype
(AnySplat's aggregator is stored in bf16).

Sources: `.safetensors` (read here without torch, bf16 included) or `.pt`/`.pth` (via
torch.load(weights_only=True), only if torch is installed), or `.npz` (golden fixtures, keys
`sd/<name>`). Tensors we have no home for (VGGT's track head, AnySplat's distill copies) are
reported as unexpected; our parameters without a source are reported as missing, split into
ArtSplat's new parts (expected: state tokens, CSA, joint head, LoRA) and the rest.

CLI (`artsplat convert-weights` calls `main`):
  python -m artsplat_jax.model.weights --input VGGT-1B.safetensors --input anysplat.safetensors \
      --output ckpt/ --config full
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import struct as _struct
import sys
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from artsplat_jax.model.artsplat import abstract_init, init, param_path, weight_layouts
from artsplat_jax.model.checkpoint_formats import load_config, load_params, save_params
from artsplat_jax.model.config import ModelConfig

# The orbax checkpoint functions live in `model.checkpoint_formats` (with the npz format);
# they stay importable from here, where `convert-weights` always found them.
__all__ = [
  "ConversionReport",
  "convert_state_dict",
  "layout_shape",
  "load_config",
  "load_params",
  "main",
  "manifest_coverage",
  "module_kinds",
  "read_safetensors",
  "read_state_dict",
  "save_params",
  "source_to_path",
  "to_our_layout",
]

# Parameters no public checkpoint provides (ArtSplat's additions).
NEW_PART_PATTERNS = (r"^aggregator/state_token$", r"^csa/", r"^joint_head/", r"/lora_[ab]$")
# Source prefixes we drop silently-but-reported (no counterpart in the model by design).
IGNORED_SOURCE_PATTERNS = (r"^track_head\.", r"^encoder\.distill_", r"^distill_")


@dataclasses.dataclass
class ConversionReport:
  """What a conversion did. `missing_new` are expected (ArtSplat's new parts keep their init)."""

  loaded: List[str]
  missing: List[str]  # our params without a source that a checkpoint should provide
  missing_new: List[str]  # our new parts (state tokens, CSA, joint head, LoRA)
  unexpected: List[str]  # source tensors with no parameter here
  ignored: List[str]  # source tensors dropped by design (track head, distill copies)

  def summary(self) -> str:
    def head(xs, n=8):
      return ", ".join(xs[:n]) + (f", ... (+{len(xs) - n})" if len(xs) > n else "")

    return (
      f"loaded {len(self.loaded)} tensors; missing {len(self.missing)} [{head(self.missing)}]; "
      f"new parts kept at init {len(self.missing_new)}; unexpected {len(self.unexpected)} "
      f"[{head(self.unexpected)}]; ignored {len(self.ignored)}"
    )


# ------------------------------------------------------------------ reading state dicts
_ST_DTYPES = {
  "F64": np.float64,
  "F32": np.float32,
  "F16": np.float16,
  "I64": np.int64,
  "I32": np.int32,
  "I16": np.int16,
  "I8": np.int8,
  "U8": np.uint8,
  "BOOL": np.bool_,
}


def read_safetensors(path) -> Dict[str, np.ndarray]:
  """{name: array} of a .safetensors file, memory-mapped; BF16 via ml_dtypes (no torch)."""
  import ml_dtypes

  path = Path(path)
  with open(path, "rb") as f:
    n = _struct.unpack("<Q", f.read(8))[0]
    header = json.loads(f.read(n))
  base = 8 + n
  mm = np.memmap(path, dtype=np.uint8, mode="r")
  out = {}
  for name, info in header.items():
    if name == "__metadata__":
      continue
    code = info["dtype"]
    dt = ml_dtypes.bfloat16 if code == "BF16" else _ST_DTYPES.get(code)
    if dt is None:
      raise ValueError(f"read_safetensors: {path}: tensor {name!r} has unsupported dtype {code}")
    a, b = info["data_offsets"]
    out[name] = mm[base + a : base + b].view(dt).reshape(info["shape"])
  return out


def read_state_dict(path) -> Dict[str, np.ndarray]:
  """Load a state dict from .safetensors, .pt/.pth/.bin (torch, weights_only) or .npz."""
  path = Path(path)
  suf = path.suffix.lower()
  if suf == ".safetensors":
    return read_safetensors(path)
  if suf == ".npz":
    z = np.load(path)
    keys = [k for k in z.files if k.startswith("sd/")]
    if keys:
      return {k[3:]: z[k] for k in keys}
    return {k: z[k] for k in z.files}
  if suf in (".pt", ".pth", ".bin"):
    try:
      import torch
    except ImportError as e:
      raise ValueError(
        f"read_state_dict: {path} needs torch (not installed); convert it to .safetensors first"
      ) from e
    sd = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(sd, dict) and "model" in sd and isinstance(sd["model"], dict):
      sd = sd["model"]
    return {k: v.float().numpy() if v.dtype == torch.bfloat16 else v.numpy() for k, v in sd.items()}
  raise ValueError(f"read_state_dict: unknown checkpoint format {path.suffix!r} ({path})")


def source_to_path(name: str) -> str:
  """PyTorch state-dict name -> our parameter path ('encoder.' prefix stripped)."""
  if name.startswith("encoder."):
    name = name[len("encoder.") :]
  return name.replace(".", "/")


# ------------------------------------------------------------------ layouts
def module_kinds(cfg: ModelConfig) -> Dict[str, str]:
  """{param path: 'linear' | 'conv' | 'convT'} for every weight whose layout differs from
  PyTorch's (from an abstract model; no allocation)."""
  return weight_layouts(cfg)


_PERMS = {"linear": (1, 0), "conv": (2, 3, 1, 0), "convT": (0, 2, 3, 1)}


def to_our_layout(arr: np.ndarray, kind: Optional[str]) -> np.ndarray:
  """PyTorch tensor -> our layout for a module kind (None: unchanged)."""
  if kind is None:
    return arr
  if arr.ndim != len(_PERMS[kind]):
    raise ValueError(
      f"to_our_layout: a {kind} weight needs {len(_PERMS[kind])} dims, got shape {arr.shape}"
    )
  return np.ascontiguousarray(np.transpose(arr, _PERMS[kind]))


def layout_shape(shape: Sequence[int], kind: Optional[str]) -> Tuple[int, ...]:
  """The shape `to_our_layout` would produce, without touching data."""
  shape = tuple(int(s) for s in shape)
  if kind is None or len(shape) != len(_PERMS[kind]):
    return shape
  return tuple(shape[i] for i in _PERMS[kind])


def _is_new(path: str) -> bool:
  return any(re.search(p, path) for p in NEW_PART_PATTERNS)


def convert_state_dict(
  sources: Sequence[Mapping[str, np.ndarray]],
  cfg: ModelConfig,
  params=None,
  *,
  seed: int = 0,
  strict_shapes: bool = True,
):
  """Map one or more PyTorch state dicts onto ArtSplat params. Later sources override earlier
  ones (pass VGGT-1B then AnySplat). -> (params, ConversionReport).

  `params`: existing params to fill (default: fresh `init(cfg, seed)`; ArtSplat's new parts keep
  those values). A shape mismatch raises ValueError naming the tensor (strict_shapes) or is
  reported as unexpected.
  """
  if params is None:
    _, params = init(cfg, seed)
  kinds = module_kinds(cfg)
  flat, treedef = jax.tree_util.tree_flatten_with_path(params)
  paths = [param_path(p) for p, _ in flat]
  index = {p: i for i, p in enumerate(paths)}
  leaves = [v for _, v in flat]
  loaded, unexpected, ignored = set(), [], []
  for sd in sources:
    for name, arr in sd.items():
      if any(re.search(p, name) for p in IGNORED_SOURCE_PATTERNS):
        ignored.append(name)
        continue
      path = source_to_path(name)
      if path not in index:
        unexpected.append(name)
        continue
      i = index[path]
      kind = kinds.get(path)
      got = layout_shape(np.shape(arr), kind)
      if got != tuple(leaves[i].shape):
        msg = (
          f"convert_state_dict: {name!r} -> {path!r}: shape {got} (our layout) "
          f"!= parameter shape {tuple(leaves[i].shape)}"
        )
        if strict_shapes:
          raise ValueError(msg)
        unexpected.append(name)
        continue
      val = to_our_layout(np.asarray(arr), kind)
      leaves[i] = jnp.asarray(
        val.astype(np.float32) if val.dtype != np.float32 else val, dtype=leaves[i].dtype
      )
      loaded.add(path)
  params = jax.tree_util.tree_unflatten(treedef, leaves)
  not_loaded = [p for p in paths if p not in loaded]
  report = ConversionReport(
    loaded=sorted(loaded),
    missing=[p for p in not_loaded if not _is_new(p)],
    missing_new=[p for p in not_loaded if _is_new(p)],
    unexpected=unexpected,
    ignored=ignored,
  )
  return params, report


def manifest_coverage(manifest: Mapping[str, Sequence[int]], cfg: ModelConfig):
  """Check a name -> shape manifest against the abstract model at `cfg` (no allocation).

  -> (mapped, unexpected, shape_mismatch, missing): source names that land on a parameter of
  the same shape; names with no parameter; (name, source shape, our shape) mismatches; our
  params (not new parts) without a source in the manifest.
  """
  kinds = module_kinds(cfg)
  _, shapes = abstract_init(cfg)
  ours = {param_path(p): tuple(v.shape) for p, v in jax.tree_util.tree_flatten_with_path(shapes)[0]}
  mapped, unexpected, mismatch = [], [], []
  for name, shape in manifest.items():
    path = source_to_path(name)
    if path not in ours:
      unexpected.append(name)
      continue
    got = layout_shape(shape, kinds.get(path))
    if got != ours[path]:
      mismatch.append((name, tuple(shape), ours[path]))
    else:
      mapped.append(name)
  have = {source_to_path(n) for n in mapped}
  missing = [p for p in ours if p not in have and not _is_new(p)]
  return mapped, unexpected, mismatch, missing


# ------------------------------------------------------------------ CLI
def _config_from_arg(arg: str) -> ModelConfig:
  if arg == "full":
    return ModelConfig.full()
  if arg == "tiny":
    return ModelConfig.tiny()
  if arg == "vggt":  # VGGT-1B itself: no ArtSplat parts, with the point head
    return ModelConfig.full(
      use_point_head=True,
      use_state_tokens=False,
      use_csa=False,
      use_joint_head=False,
      use_gaussian_head=False,
      lora_rank=0,
    )
  p = Path(arg)
  if p.exists():
    return ModelConfig(**json.loads(p.read_text()))
  raise ValueError(f"--config: expected full | tiny | vggt | a JSON file, got {arg!r}")


def main(argv: Optional[Sequence[str]] = None) -> int:
  ap = argparse.ArgumentParser(
    prog="artsplat convert-weights",
    description="Convert VGGT / AnySplat weights to an ArtSplat orbax checkpoint.",
  )
  ap.add_argument(
    "--input",
    action="append",
    required=True,
    help="state dict (.safetensors / .pt / .npz); repeat: later ones override",
  )
  ap.add_argument("--output", required=True, help="checkpoint directory")
  ap.add_argument("--config", default="full", help="full | tiny | vggt | path to config JSON")
  ap.add_argument("--seed", type=int, default=0, help="init seed of the parts without a source")
  ap.add_argument(
    "--allow-missing",
    action="store_true",
    help="write even if pretrained parameters (not ArtSplat's new parts) are missing",
  )
  args = ap.parse_args(argv)
  cfg = _config_from_arg(args.config)
  sources = []
  for p in args.input:
    print(f"reading {p}", file=sys.stderr)
    sources.append(read_state_dict(p))
  params, rep = convert_state_dict(sources, cfg, seed=args.seed)
  print(rep.summary())
  if rep.missing and not args.allow_missing:
    print(
      "error: pretrained parameters missing (use --allow-missing to write anyway)", file=sys.stderr
    )
    return 2
  out = save_params(params, args.output, cfg)
  print(f"wrote {out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
