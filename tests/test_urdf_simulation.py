"""The exported URDF simulates: gravity along the estimated down, no contacts between links at
rest, 1 s of MuJoCo at rest stays within the joint limits with no link flying off; the oracle's
up agrees with the ground truth's; metric scale; collision pieces are disjoint."""

import numpy as np
import pytest
from helpers.data import build_store
from helpers.infer import synthetic_preds
from helpers.sim import simulate_at_rest

from artsplat_jax.data.pipeline import load_eval_example
from artsplat_jax.infer import collision, export, frame
from artsplat_jax.infer.oracle import ORACLE_POST, oracle_predictions
from artsplat_jax.infer.reconstruction import PostConfig, postprocess

# MuJoCo's joint limits are soft constraints (default solref 0.02 s): a part resting on its
# limit under gravity sinks ~1e-3 rad / units into it.
LIMIT_TOL = 5e-3


@pytest.fixture(scope="module")
def objects(tmp_path_factory):
  """Oracle reconstructions of rendered objects (56^2): a cabinet (doors + drawers) and a
  laptop (a lid on a horizontal hinge, which gravity pulls onto its limit)."""
  out = []
  for cat, seed in (("cabinet", 0), ("laptop", 3)):
    root = build_store(
      tmp_path_factory.mktemp(cat) / "ds", test=1, size=56, seed=seed, categories=cat
    )
    ex = load_eval_example(root, 0)
    rec = postprocess(oracle_predictions(ex), ORACLE_POST)
    urdf = export.write_urdf(tmp_path_factory.mktemp(cat + "_urdf"), rec)
    out.append((ex, rec, urdf))
  return out


def _extent(rec):
  return float(np.ptp(rec.means, 0).max())


def test_oracle_up_agrees_with_the_ground_truth_up(objects):
  for ex, rec, _ in objects:
    gt = ex["world_to_canonical"][:3, :3] @ [0.0, 0.0, 1.0]  # the renderer's z is up
    gt /= np.linalg.norm(gt)
    g = frame.gravity_frame(rec)
    assert g["up_source"] == "cameras"
    assert np.degrees(np.arccos(np.clip(g["up"] @ gt, -1, 1))) < 5.0


def test_urdf_is_gravity_aligned_and_keeps_the_camera_0_transform(objects):
  import mujoco
  import yourdfpy

  _, rec, path = objects[0]
  fr = export.read_urdf_frame(path)
  C = fr["canonical_from_urdf"]
  up = frame.gravity_frame(rec)["up"]
  model = mujoco.MjModel.from_xml_path(str(path))
  g = C[:3, :3] @ model.opt.gravity  # gravity in the canonical frame
  np.testing.assert_allclose(g / np.linalg.norm(g), -up, atol=1e-6)
  robot = yourdfpy.URDF.load(str(path), load_meshes=False)
  np.testing.assert_allclose(robot.get_transform("camera_0", "base"), fr["camera_pose"], atol=1e-6)
  np.testing.assert_allclose(
    np.linalg.inv(C), export.urdf_frame(rec)["urdf_from_canonical"], atol=1e-6
  )
  # the object stands on z = 0 of the URDF
  z = (rec.means @ np.linalg.inv(C)[:3, :3].T + np.linalg.inv(C)[:3, 3])[:, 2]
  assert abs(np.quantile(z, 0.01)) < 1e-6 and np.median(z) > 0


@pytest.mark.parametrize("which", [0, 1])
def test_one_second_of_mujoco_at_rest(objects, which):
  ex, rec, path = objects[which]
  assert len(rec.parts) >= 1
  r = simulate_at_rest(path, seconds=1.0)
  assert r["contacts_at_rest"] == 0, r["penetration"]
  assert r["finite"]
  assert r["max_limit_violation"] < LIMIT_TOL
  assert r["max_body_travel"] < _extent(rec)  # nothing flies off
  m = r["model"]
  assert m.njnt == len(rec.parts) and bool(m.jnt_limited.all())
  assert (m.body_mass[1:] > 0).all()


def test_the_synthetic_object_also_simulates_and_scales(tmp_path):
  rec = postprocess(synthetic_preds(n_per_part=800), PostConfig(voxel_size=None))
  a = export.write_urdf(tmp_path / "a", rec)
  b = export.write_urdf(tmp_path / "b", rec, scale=0.5)
  ra, rb = simulate_at_rest(a), simulate_at_rest(b)
  for r in (ra, rb):
    assert r["contacts_at_rest"] == 0 and r["finite"]
    assert r["max_limit_violation"] < LIMIT_TOL
  ma, mb = ra["model"], rb["model"]
  pri = [i for i in range(ma.njnt) if ma.jnt_type[i] == 2]  # mjJNT_SLIDE
  rev = [i for i in range(ma.njnt) if ma.jnt_type[i] == 3]  # mjJNT_HINGE
  assert pri and rev
  np.testing.assert_allclose(mb.jnt_range[pri], 0.5 * ma.jnt_range[pri], rtol=1e-6)
  np.testing.assert_allclose(mb.jnt_range[rev], ma.jnt_range[rev], rtol=1e-6)
  fa, fb = export.read_urdf_frame(a), export.read_urdf_frame(b)
  assert fb["scale"] == 0.5
  p = rec.means[:50].astype(np.float64)
  ua = (
    p @ np.linalg.inv(fa["canonical_from_urdf"])[:3, :3].T
    + np.linalg.inv(fa["canonical_from_urdf"])[:3, 3]
  )
  ub = (
    p @ np.linalg.inv(fb["canonical_from_urdf"])[:3, :3].T
    + np.linalg.inv(fb["canonical_from_urdf"])[:3, 3]
  )
  np.testing.assert_allclose(ub, 0.5 * ua, atol=1e-6)
  with pytest.raises(ValueError, match="scale"):
    export.write_urdf(tmp_path / "c", rec, scale=0.0)


def test_separated_pieces_are_disjoint():
  """Overlapping boxes of two links come out separated by a plane slab >= GAP, checked
  exactly with a linear program (two hulls meet iff a convex combination of each agrees)."""
  from scipy.optimize import linprog

  rng = np.random.default_rng(0)
  pieces = []
  for link in range(3):
    for _ in range(3):
      c = rng.uniform(-0.1, 0.1, 3)
      pieces.append((link, c + rng.uniform(-0.08, 0.08, (30, 3))))
  out = collision.separate_pieces(pieces, gap=0.004)
  assert len(out) >= 5

  def meet(a, b, margin):
    # grow b by `margin` in every axis direction (a box around each vertex) and test
    bb = np.concatenate([b + margin * s for s in np.vstack([np.eye(3), -np.eye(3)])])
    na, nb = len(a), len(bb)
    A_eq = np.zeros((5, na + nb))
    A_eq[:3, :na], A_eq[:3, na:] = a.T, -bb.T
    A_eq[3, :na], A_eq[4, na:] = 1, 1
    res = linprog(np.zeros(na + nb), A_eq=A_eq, b_eq=[0, 0, 0, 1, 1], bounds=(0, None))
    return res.status == 0

  overlapping_before = sum(
    meet(a, b, 0.0) for i, (ka, a) in enumerate(pieces) for kb, b in pieces[i + 1 :] if ka != kb
  )
  assert overlapping_before > 3
  for i, (ka, a) in enumerate(out):
    for kb, b in out[i + 1 :]:
      if ka != kb:
        assert not meet(a, b, 0.001), (ka, kb)


def test_damping_bounds_the_speed_gravity_can_give_a_part(tmp_path):
  """Gravity alone cannot drive any joint faster than URDF_MAX_GRAVITY_SPEED: each joint's
  damping is at least the largest gravity pull on its link over that speed (light parts far
  from their hinge would otherwise swing through MuJoCo's soft limits)."""
  rec = postprocess(synthetic_preds(n_per_part=800), PostConfig(voxel_size=None))
  m = simulate_at_rest(export.write_urdf(tmp_path / "a", rec), seconds=0.0)["model"]
  g = float(np.linalg.norm(m.opt.gravity))
  for j in range(m.njnt):
    b, dof = m.jnt_bodyid[j], m.jnt_dofadr[j]
    if m.jnt_type[j] == 3:  # hinge: COM offset from the axis line, in the body frame
      r = m.body_ipos[b] - m.jnt_pos[j]
      a = m.jnt_axis[j]
      pull = m.body_mass[b] * g * np.linalg.norm(r - (r @ a) * a)
    else:
      pull = m.body_mass[b] * g
    assert m.dof_damping[dof] >= pull / export.URDF_MAX_GRAVITY_SPEED * (1 - 1e-6)
