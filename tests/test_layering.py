"""The packages form layers and import only downwards: no import cycle between packages.

  geometry  ->  splat / model / data  ->  losses  ->  train / infer  ->  eval  ->  cli

A package may import packages of lower layers (and, within its own layer, another package as
long as no cycle forms); nothing imports upwards. Every `import artsplat_jax.X...` counts,
including the ones inside functions (a deferred import hides a cycle from Python, not from the
reader). The check reads the source (ast), so it needs nothing installed beyond the repository.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "artsplat_jax"

LAYERS = (
  ("geometry", "io_json", "native_build"),
  ("splat", "model", "data"),
  ("losses",),
  ("train", "infer"),
  ("eval",),
  ("cli",),
)
LAYER = {pkg: i for i, names in enumerate(LAYERS) for pkg in names}

# Upward edges that remain because the importing file belongs to another engineer's work in
# progress; each names its file and why. Remove an entry once its import is changed (the test
# below fails while an entry is stale, so they cannot linger).
KNOWN_EXCEPTIONS = {}


def _package_of(path: Path, root: Path) -> str:
  rel = path.relative_to(root).parts
  return rel[0] if len(rel) > 1 else rel[0][:-3]  # artsplat_jax/cli.py -> "cli"


def import_edges(root: Path = ROOT) -> dict:
  """{(importer package, imported package): sorted ['file -> module', ...]} of every import
  between two different top-level packages of artsplat_jax (the root package's own
  attributes, e.g. `__version__`, are not a package)."""
  edges = {}
  for path in sorted(root.rglob("*.py")):
    src_pkg = _package_of(path, root)
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
      if isinstance(node, ast.Import):
        mods = [a.name for a in node.names]
      elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
        mods = (
          [f"{node.module}.{a.name}" for a in node.names]
          if node.module == "artsplat_jax"
          else [node.module]
        )
      else:
        continue
      for mod in mods:
        parts = mod.split(".")
        if parts[0] != "artsplat_jax" or len(parts) < 2:
          continue
        dst_pkg = parts[1]
        if dst_pkg == src_pkg or dst_pkg not in LAYER:
          continue
        where = f"{path.relative_to(root)}:{node.lineno} -> {mod}"
        edges.setdefault((src_pkg, dst_pkg), []).append(where)
  return {k: sorted(v) for k, v in edges.items()}


def upward_edges(edges: dict) -> dict:
  return {(a, b): w for (a, b), w in edges.items() if LAYER[b] > LAYER[a]}


def find_cycle(edges) -> list:
  """One cycle [p0, p1, ..., p0] in the package graph given by `edges` (pairs), or []."""
  graph = {}
  for a, b in edges:
    graph.setdefault(a, set()).add(b)
  state, stack = {}, []

  def visit(node):
    state[node] = "open"
    stack.append(node)
    for nxt in sorted(graph.get(node, ())):
      if state.get(nxt) == "open":
        return stack[stack.index(nxt) :] + [nxt]
      if nxt not in state:
        found = visit(nxt)
        if found:
          return found
    state[node] = "done"
    stack.pop()
    return []

  for node in sorted(graph):
    if node not in state:
      found = visit(node)
      if found:
        return found
  return []


def test_every_package_has_a_layer():
  pkgs = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
  pkgs |= {p.stem for p in ROOT.glob("*.py") if p.stem != "__init__"}
  assert pkgs == set(LAYER), f"give these packages a layer: {sorted(pkgs ^ set(LAYER))}"


def test_no_package_imports_upwards():
  up = upward_edges(import_edges())
  unexpected = {k: v for k, v in up.items() if k not in KNOWN_EXCEPTIONS}
  assert not unexpected, (
    "upward imports (see the layer order in this file's docstring):\n"
    + "\n".join(f"  {a} -> {b}: {w}" for (a, b), w in sorted(unexpected.items()))
  )


def test_known_exceptions_still_exist():
  """An exception whose import is gone must be deleted from KNOWN_EXCEPTIONS."""
  up = upward_edges(import_edges())
  stale = sorted(k for k in KNOWN_EXCEPTIONS if k not in up)
  assert not stale, f"remove these from KNOWN_EXCEPTIONS (fixed): {stale}"


def test_no_import_cycle_between_packages():
  edges = [k for k in import_edges() if k not in KNOWN_EXCEPTIONS]
  cycle = find_cycle(edges)
  assert not cycle, "import cycle between packages: " + " -> ".join(cycle)


def test_the_checks_can_fail(tmp_path):
  """A package tree with an upward import and a cycle is caught by both checks."""
  for pkg, body in (
    ("geometry", "from artsplat_jax.losses import x\n"),
    ("losses", "def f():\n    from artsplat_jax.geometry import y\n"),
  ):
    (tmp_path / pkg).mkdir()
    (tmp_path / pkg / "__init__.py").write_text(body)
  edges = import_edges(tmp_path)
  assert set(edges) == {("geometry", "losses"), ("losses", "geometry")}
  assert set(upward_edges(edges)) == {("geometry", "losses")}
  assert find_cycle(edges) in (["geometry", "losses", "geometry"], ["losses", "geometry", "losses"])
  assert find_cycle([("a", "b"), ("b", "c")]) == []


@pytest.mark.parametrize(
  "old,new",
  [
    ("artsplat_jax.losses.consistency", "artsplat_jax.geometry.parts"),
    ("artsplat_jax.eval.meshing", "artsplat_jax.geometry.surfaces"),
    ("artsplat_jax.data.pipeline", "artsplat_jax.data.example"),
    ("artsplat_jax.model.weights", "artsplat_jax.model.checkpoint_formats"),
    ("artsplat_jax.infer.predict", "artsplat_jax.model.checkpoint_formats"),
  ],
)
def test_moved_functions_keep_their_old_import_paths(old, new):
  import importlib

  old_mod, new_mod = importlib.import_module(old), importlib.import_module(new)
  names = {
    "artsplat_jax.losses.consistency": ("part_means",),
    "artsplat_jax.eval.meshing": ("density_mesh",),
    "artsplat_jax.data.pipeline": ("gt_part_meshes",),
    "artsplat_jax.model.weights": ("save_params", "load_params", "load_config"),
    "artsplat_jax.infer.predict": (
      "DEFAULT_CHECKPOINT",
      "MissingCheckpointError",
      "CorruptCheckpointError",
    ),
  }[old]
  for name in names:
    assert getattr(old_mod, name) is getattr(new_mod, name), name
