"""Strict JSON for every file the package writes: NaN and ±inf become null.

Python's `json.dumps` writes bare `NaN` / `Infinity` by default, which is not JSON (browsers,
`jq`, JavaScript's JSON.parse and most other languages reject it). `dumps` / `write` first turn
non-finite floats into None and numpy scalars/arrays into Python numbers/lists, then encode
with `allow_nan=False`, so a value the cleaning missed fails loudly instead of writing bad JSON.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

__all__ = ["clean", "dumps", "write"]


def clean(obj):
  """A copy of `obj` that `json.dumps(..., allow_nan=False)` accepts: non-finite floats ->
  None, numpy scalars/arrays -> Python numbers/lists, tuples -> lists, Paths -> str, dict keys
  -> str (as json does)."""
  if isinstance(obj, dict):
    return {(k if isinstance(k, str) else str(k)): clean(v) for k, v in obj.items()}
  if isinstance(obj, (list, tuple)):
    return [clean(v) for v in obj]
  if isinstance(obj, np.ndarray):
    return clean(obj.tolist())
  if isinstance(obj, (bool, np.bool_)):
    return bool(obj)
  if isinstance(obj, (int, np.integer)):
    return int(obj)
  if isinstance(obj, (float, np.floating)):
    f = float(obj)
    return f if math.isfinite(f) else None
  if isinstance(obj, os.PathLike):
    return str(obj)
  return obj


def dumps(obj, indent: int | None = None, **kwargs) -> str:
  """Strict JSON text of `obj` (see `clean`)."""
  import json

  return json.dumps(clean(obj), indent=indent, allow_nan=False, **kwargs)


def write(path, obj, indent: int | None = 1) -> Path:
  """Write `obj` as strict JSON to `path` (parent folders created); returns the path."""
  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  path.write_text(dumps(obj, indent=indent) + "\n")
  return path
