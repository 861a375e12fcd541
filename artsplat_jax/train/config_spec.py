"""Experiment configs named by a spec string, as `train.py --config` takes them, for scripts.

  load_config("configs/tiny_long.py:render+viewjoints")   # a config file, ':' then its argument
  load_config("tiny_long:render")                         # the same, by the configs/ module name

The argument after the first ':' goes to the file's `get_config(arg)`; without one,
`get_config()` is called with no argument (the file's default), as ml_collections'
`config_flags.DEFINE_config_file` does for `train.py` and `train.export`.
"""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path


def load_config(spec: str):
  """The ConfigDict that `spec` ("path/to/file.py[:arg]" or "module[:arg]") names.

  A bare name (no '/' and no '.py') is a module of the installed `configs` package. Raises
  FileNotFoundError / ModuleNotFoundError naming the spec, ValueError when the file defines no
  get_config.
  """
  target, sep, arg = spec.partition(":")
  if not target:
    raise ValueError(f"config spec {spec!r}: give a config file or configs/ module before ':'")
  if target.endswith(".py") or "/" in target:
    path = Path(target)
    if not path.is_file():
      raise FileNotFoundError(f"config spec {spec!r}: no config file {path}")
    mod_spec = importlib.util.spec_from_file_location(f"_config_{path.stem}", path)
    mod = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(mod)
  else:
    try:
      mod = importlib.import_module(f"configs.{target}")
    except ModuleNotFoundError as e:
      raise ModuleNotFoundError(
        f"config spec {spec!r}: no module configs.{target} (names are the files in configs/)"
      ) from e
  get_config = getattr(mod, "get_config", None)
  if get_config is None:
    raise ValueError(f"config spec {spec!r}: {target} defines no get_config()")
  return get_config(arg) if sep else get_config()
