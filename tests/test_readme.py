"""README.md stays true to the code: its `artsplat` command lines parse with the real parser
(sub-command and every flag), its `python -m` / `train.py` flags exist, its Python snippet's
imports resolve, and the files and configs it names exist. Fast: nothing runs."""

import argparse
import importlib
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _blocks(lang):
  return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def _command_lines():
  """Shell command lines of the ```bash blocks (continuations joined, comments dropped)."""
  lines = []
  for block in _blocks("bash"):
    for line in block.replace("\\\n", " ").splitlines():
      line = line.split(" #", 1)[0].strip()
      if line and not line.startswith("#"):
        lines += [part.strip() for part in line.split("&&")]
  return lines


def _subparsers(parser):
  for action in parser._actions:
    if isinstance(action, argparse._SubParsersAction):
      return action.choices
  return {}


def test_readme_has_commands_to_check():
  assert sum(line.startswith("artsplat ") for line in _command_lines()) >= 8


@pytest.mark.parametrize("line", [c for c in _command_lines() if c.startswith("artsplat ")])
def test_artsplat_command_lines_parse(line):
  from artsplat_jax import cli

  argv = shlex.split(line)[1:]
  if argv[0] in ("data", "convert-weights"):  # delegated: they parse their own arguments
    return
  if "--help" in argv:
    assert argv[0] in _subparsers(cli.build_parser()), line
    return
  parser = cli.build_parser()
  args = parser.parse_args(argv)  # SystemExit (a test error) on any unknown flag
  assert args.fn is not None, line
  # argparse also takes unambiguous prefixes: the README must spell every flag out
  known = _options(parser) | _options(_subparsers(parser)[argv[0]])
  assert _flags(line) <= known, (line, _flags(line) - known)


def _options(parser):
  return {o for a in parser._actions for o in a.option_strings}


def _flags(line):
  return {t.split("=", 1)[0] for t in shlex.split(line) if t.startswith("--")}


def test_module_command_flags_exist():
  """`python -m artsplat_jax.data.build` / `train.py` / `train.export` flags of the README."""
  from artsplat_jax.data import build

  absl_flags = {"--config", "--workdir", "--coordinator_address", "--num_processes"}
  absl_flags |= {"--process_id", "--out", "--step", "--command"}
  checked = 0
  for line in _command_lines():
    if line.startswith("python -m artsplat_jax.data.build"):
      build.parse_args(shlex.split(line)[3:])  # the builder's own checks: SystemExit if wrong
      assert _flags(line) <= _options(build.build_parser()), line  # spelt out, not prefixes
      checked += 1
    elif line.startswith(("python train.py", "python -m artsplat_jax.train.export")):
      plain = {f for f in _flags(line) if not f.startswith("--config.")}
      assert plain <= absl_flags, (line, plain - absl_flags)
      for cfg in re.findall(r"--config=(configs/[\w.]+\.py)", line):
        assert (ROOT / cfg).is_file(), cfg
      checked += 1
  assert checked >= 5


def test_python_snippet_imports_resolve():
  snippets = _blocks("python")
  assert snippets
  for code in snippets:
    compile(code, "README.md", "exec")
    for mod, names in re.findall(r"^from (artsplat_jax[\w.]*) import (.+)$", code, flags=re.M):
      m = importlib.import_module(mod)
      for name in (n.strip() for n in names.split(",")):
        assert hasattr(m, name) or importlib.util.find_spec(f"{mod}.{name}"), (mod, name)


def test_named_repository_paths_exist():
  paths = set(re.findall(r"`((?:configs|docs|benchmarks|artsplat_jax|tests)/[\w./-]+)`", README))
  assert len(paths) > 10
  missing = [p for p in sorted(paths) if not (ROOT / p.rstrip("/")).exists() and "*" not in p]
  assert not missing, missing
