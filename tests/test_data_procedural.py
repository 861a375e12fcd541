"""Procedural objects: format, determinism, and GT joints that reproduce the URDF motion."""

import filecmp

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artsplat_jax import geometry
from artsplat_jax.data import render
from artsplat_jax.data.assets import load_object
from artsplat_jax.data.procedural import CATEGORIES, MAX_JOINTS, generate_object
from artsplat_jax.geometry import JointType

_articulate = jax.jit(geometry.articulate)


def _articulate_padded(points, jtype, axis, pivot, delta):
  """geometry.articulate on points [n, 3], padded to a fixed size so jit compiles once."""
  n = len(points)
  pad = np.zeros((4096, 3), np.float32)
  assert n <= len(pad)
  pad[:n] = points
  q = jnp.tile(jnp.array([1.0, 0, 0, 0]), (len(pad), 1))
  moved, _ = _articulate(
    jnp.asarray(pad),
    q,
    jnp.int32(jtype),
    jnp.asarray(axis, jnp.float32),
    jnp.asarray(pivot, jnp.float32),
    jnp.float32(delta),
  )
  return np.asarray(moved, np.float64)[:n]


def test_at_least_8_categories():
  assert len(CATEGORIES) >= 8
  with pytest.raises(ValueError, match="unknown category"):
    generate_object("spaceship", 0, "/tmp/never")


@pytest.mark.parametrize("category", CATEGORIES)
def test_gt_joint_moves_part_from_a_to_b(category, tmp_path):
  """Moving part k's state-a mesh by its GT joint (geometry.articulate) lands on its state-b mesh."""
  rng = np.random.default_rng(CATEGORIES.index(category))
  for seed in (1, 7):
    obj = load_object(generate_object(category, seed, tmp_path / f"{category}_{seed}"))
    J = len(obj.joints)
    assert 1 <= J <= MAX_JOINTS
    center, scale = render.normalization(obj)
    sa, sb = rng.random(J), rng.random(J)
    ma, mb = obj.meshes_at(sa), obj.meshes_at(sb)
    va, vb = obj.joint_values(sa), obj.joint_values(sb)
    np.testing.assert_array_equal(ma[0].vertices, mb[0].vertices)  # base is static
    for k, j in enumerate(obj.joints, start=1):
      # normalized frame, as the pipeline uses it
      pa = (ma[k].vertices - center) * scale
      pb = (mb[k].vertices - center) * scale
      piv = (j.pivot - center) * scale
      delta = (vb[k - 1] - va[k - 1]) * (scale if j.type == JointType.PRISMATIC else 1.0)
      moved = _articulate_padded(pa, j.type, j.axis, piv, delta)
      err = np.abs(moved - pb).max()
      assert err < 1e-5 * render.EXTENT, (category, seed, k, err)
      assert np.abs(pa - pb).max() > 1e-3 or abs(sb[k - 1] - sa[k - 1]) < 0.05


def test_deterministic_and_textured(tmp_path):
  a = generate_object("cabinet", 3, tmp_path / "a")
  b = generate_object("cabinet", 3, tmp_path / "b")
  c = generate_object("cabinet", 4, tmp_path / "c")
  files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.name != "meta.json")
  assert (a / "mobility.urdf").is_file() and any(f.suffix == ".png" for f in files)
  match, mismatch, errors = filecmp.cmpfiles(a, b, [str(f) for f in files], shallow=False)
  assert not mismatch and not errors
  assert (a / "mobility.urdf").read_text() != (c / "mobility.urdf").read_text()
  obj = load_object(a)
  assert all(p.texture is not None and p.uv is not None for p in obj.pieces)


def test_covers_revolute_prismatic_multi_joint_and_hinge_sides(tmp_path):
  types, counts, axes = set(), [], set()
  for cat in CATEGORIES:
    for seed in range(4):
      obj = load_object(generate_object(cat, seed, tmp_path / f"{cat}{seed}"), load_meshes=False)
      types |= {j.type for j in obj.joints}
      counts.append(len(obj.joints))
      axes |= {tuple(np.round(j.axis, 3)) for j in obj.joints if j.type == JointType.REVOLUTE}
  assert types == {1, 2}
  assert max(counts) >= 6 and min(counts) == 1
  # hinges about +-z (left/right) and +-x (top/bottom / lids) all occur
  assert {(0, 0, 1), (0, 0, -1), (1, 0, 0), (-1, 0, 0)} <= axes
