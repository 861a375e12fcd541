"""Post-processing knobs by name: the one mapping from settings onto `PostConfig`.

Keys are `PostConfig`'s fields (`voxel_size`, `min_opacity`, `conf_quantile`) and, for part
discovery, `parts.<PartConfig field>` (`parts.min_part_size`, `parts.split_gap`, ...). The
defaults are the dataclasses' own, so there is no second copy of any default here. The CLI's
`--post KEY=VALUE` (reconstruct / evaluate / demo) goes through `post_config`; so can any caller
holding a flat or nested mapping (e.g. a ConfigDict's `to_dict()`).
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any, Mapping

from artsplat_jax.infer.parts import PartConfig
from artsplat_jax.infer.reconstruction import PostConfig

__all__ = ["post_keys", "post_config", "parse_settings"]

_NESTED = {"parts": PartConfig}  # PostConfig fields that are dataclasses of their own


def post_keys(base: PostConfig | None = None) -> dict[str, Any]:
  """{key: current value} of every knob of `base` (default: PostConfig()), nested ones dotted."""
  base = PostConfig() if base is None else base
  out = {}
  for f in dataclasses.fields(PostConfig):
    value = getattr(base, f.name)
    if f.name in _NESTED:
      for g in dataclasses.fields(_NESTED[f.name]):
        out[f"{f.name}.{g.name}"] = getattr(value, g.name)
    else:
      out[f.name] = value
  return out


def _annotation(cls, name) -> str:
  return str(next(f.type for f in dataclasses.fields(cls) if f.name == name))


def _convert(key: str, value, default, annotation: str):
  """`value` (a Python value, or a string from the command line) as the type of the field."""
  optional = "None" in annotation
  if isinstance(value, str):
    text = value.strip()
    if optional and text.lower() in ("none", "null"):
      return None
    try:
      value = json.loads(text.lower() if text.lower() in ("true", "false") else text)
    except json.JSONDecodeError:
      raise ValueError(f"post-processing key {key}: cannot read {value!r} as a value") from None
  if value is None:
    if optional:
      return None
    raise ValueError(f"post-processing key {key} cannot be None")
  kind = type(default) if default is not None else float
  if kind is bool:
    if isinstance(value, bool):
      return value
  elif kind is int:
    if isinstance(value, int) and not isinstance(value, bool):
      return value
    if isinstance(value, float) and value.is_integer():
      return int(value)
  elif kind is float:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
      return float(value)
  raise ValueError(f"post-processing key {key} takes a {kind.__name__}, got {value!r}")


def _flatten(settings: Mapping, prefix: str = "") -> dict:
  out = {}
  for k, v in settings.items():
    if isinstance(v, Mapping):
      out.update(_flatten(v, f"{prefix}{k}."))
    else:
      out[f"{prefix}{k}"] = v
  return out


def post_config(settings: Mapping | None = None, base: PostConfig | None = None) -> PostConfig:
  """`base` (default: PostConfig()) with `settings` applied.

  settings: flat {"voxel_size": 0.01, "parts.min_part_size": 10} or nested {"parts": {...}};
  values are Python values or strings (parsed as JSON numbers / true / false / none).
  Unknown keys and values of the wrong type raise ValueError naming the key.
  """
  base = PostConfig() if base is None else base
  known = post_keys(base)
  flat = _flatten(settings or {})
  unknown = sorted(set(flat) - set(known))
  if unknown:
    raise ValueError(
      f"unknown post-processing key(s) {', '.join(unknown)}; known: {', '.join(known)}"
    )
  top, nested = {}, {name: {} for name in _NESTED}
  for key, value in flat.items():
    head, _, tail = key.partition(".")
    cls = _NESTED[head] if tail else PostConfig
    field = tail or head
    converted = _convert(key, value, known[key], _annotation(cls, field))
    (nested[head] if tail else top)[field] = converted
  for name, changes in nested.items():
    if changes:
      top[name] = dataclasses.replace(getattr(base, name), **changes)
  return dataclasses.replace(base, **top)


def parse_settings(items) -> dict[str, str]:
  """["KEY=VALUE", ...] (repeatable CLI option) -> {KEY: VALUE}; the last of a repeated KEY
  wins. ValueError on an item without '='."""
  out = {}
  for item in items or ():
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
      raise ValueError(f"--post {item!r}: expected KEY=VALUE (e.g. --post parts.min_part_size=10)")
    out[key.strip()] = value
  return out
