"""The learning probes (configs/tiny_probe.py): each modification changes what it says and
nothing else, a pose-first probe with the point-map loss trains through the real step (point
head gradients, joint head left out), and benchmarks/probes.py tabulates validation curves."""

import importlib.util
import json

import jax
import numpy as np
import pytest
from helpers.train import ROOT, run_steps, smoke_config

from artsplat_jax import model as model_lib
from artsplat_jax.train import loop
from artsplat_jax.train import sharding as sh
from configs import tiny_probe, tiny_stage1


def test_modifications_change_only_their_part():
  base = tiny_probe.get_config()
  s1 = tiny_stage1.get_config()
  assert base.loss.to_dict() == s1.loss.to_dict() and base.optim.lr == s1.optim.lr
  assert loop.model_config(base) == loop.model_config(s1)
  c = tiny_probe.get_config("points+pose_first+curriculum+half+patch7")
  w = c.loss.weights
  assert (w.pose, w.depth, w.points, w.joint, w.consist, w.smooth) == (3, 3, 3, 0, 0, 0)
  assert c.data.max_joints == 1 and c.data.view_curriculum == (30.0, 1800)
  assert c.data.downsample == 2 and c.data.height == 56
  m = loop.model_config(c)
  assert m.use_point_head and m.patch_size == 7 and m.embed_dim == 128
  m = loop.model_config(tiny_probe.get_config("wide+deep+dino"))
  assert (m.embed_dim, m.num_heads, m.depth, m.patch_embed) == (192, 6, 8, "dino")
  assert m.intermediate_layer_idx == (1, 3, 5, 7) and m.dino_num_heads == 6
  b2 = tiny_probe.get_config("batch2")
  assert (
    b2.data.batch_size * b2.train.eval_batches == base.data.batch_size * base.train.eval_batches
  )
  po = tiny_probe.get_config("pose_only+points").loss.weights
  assert (po.pose, po.depth, po.points, po.joint) == (3, 0, 0, 0)
  m = loop.model_config(tiny_probe.get_config("half+stem"))
  assert (m.patch_embed, m.patch_size, m.img_size) == ("conv_stem", 8, 56)
  assert tiny_probe.get_config("objpoints").loss.points.frame == "object"
  assert base.loss.points.frame == "first"
  o = tiny_probe.get_config("objframe")
  assert loop.model_config(o).camera_object_frame and o.loss.weights.pose_object == 3.0
  assert (
    o.loss.weights.pose == base.loss.weights.pose
    and not loop.model_config(base).camera_object_frame
  )
  m = loop.model_config(tiny_probe.get_config("half+stem+objframe+bins+tokbins"))
  assert m.camera_view_bins == (36, 9) and m.camera_view_bins_readout == "tokens"
  assert loop.model_config(base).camera_view_bins_readout == "camera"
  assert loop.model_config(tiny_probe.get_config("half+stem+widestem")).conv_stem_base == 32
  assert tiny_probe.get_config("ema").optim.ema_decay == 0.999 and "ema_decay" not in base.optim
  assert loop.model_config(tiny_probe.get_config("viewjoints")).joint_map_frame == "view"
  assert loop.model_config(base).joint_map_frame == "first"
  rb = tiny_probe.get_config("half+stem+objframe+bins+tokbins+relbins")
  assert loop.model_config(rb).camera_view_bins_relative and rb.loss.weights.pose_bins_rel == 1.0
  assert rb.train.init_fresh == ("view_rel_head",) and base.train.init_fresh == ()
  assert not loop.model_config(base).camera_view_bins_relative
  ra = loop.model_config(tiny_probe.get_config("half+stem+objframe+bins+tokbins+relbins+relaux"))
  assert ra.camera_view_bins_relative and not ra.camera_view_bins_relative_read
  assert loop.model_config(rb).camera_view_bins_relative_read
  with pytest.raises(ValueError, match="relaux needs relbins"):
    tiny_probe.get_config("relaux")
  ho = tiny_probe.get_config("heldout")
  assert ho.data.num_target_views == 2 and ho.loss.rgb.target_weight == 1.0
  assert base.data.num_target_views == 0 and base.loss.rgb.target_weight == 0.0
  assert loop.model_config(tiny_probe.get_config("camhead")).trainable_groups == ("camera",)
  jh = tiny_probe.get_config("jointhead")
  assert loop.model_config(jh).trainable_groups == ("joint", "csa")
  assert (jh.loss.weights.pose, jh.loss.weights.depth, jh.loss.weights.joint) == (0, 0, 5)
  lv = tiny_probe.get_config("l1values").loss.joint
  assert (lv.theta_beta, lv.d_beta) == (0.05, 0.01)
  assert base.loss.joint.theta_beta is None and base.loss.joint.d_beta is None
  with pytest.raises(ValueError, match="unknown modifications"):
    tiny_probe.get_config("points+pointz")


def _moved_groups(setup, state):
  """{parameter group: whether any of its parameters changed since the initialization}."""
  groups = model_lib.param_groups(setup.initial_params, setup.model_cfg)
  moved = {}
  for g, a, b in zip(
    jax.tree.leaves(groups),
    jax.tree.leaves(setup.initial_params),
    jax.tree.leaves(jax.device_get(state.params)),
  ):
    moved[g] = moved.get(g, False) or bool(np.any(a != b))
  return moved


def test_pose_first_points_probe_trains_the_point_head_not_the_joint_head():
  c = smoke_config(
    **{
      "loss.weights.points": 3.0,
      "loss.weights.joint": 0.0,
      "loss.weights.consist": 0.0,
      "loss.weights.smooth": 0.0,
    }
  )
  c.model.overrides["use_point_head"] = True
  mesh = sh.make_mesh(1, 1, devices=jax.devices()[:1])
  setup, state, ms = run_steps(c, mesh, 2)
  assert "points" in ms[0] and "joint" not in ms[0] and np.isfinite(ms[-1]["total"])
  moved = _moved_groups(setup, state)
  assert moved["point"] and moved["camera"] and moved["depth"]


def test_camera_head_probe_moves_only_the_camera_group():
  """`camhead`: a run that trains only the camera group leaves every other parameter as it was
  (the depth, Gaussian and joint outputs of the model it starts from stay the same)."""
  c = smoke_config()
  c.model.overrides["trainable_groups"] = ("camera",)
  mesh = sh.make_mesh(1, 1, devices=jax.devices()[:1])
  setup, state, ms = run_steps(c, mesh, 2)
  assert np.isfinite(ms[-1]["total"])
  moved = _moved_groups(setup, state)
  assert moved.pop("camera") and not any(moved.values()), moved


def _benchmark(name):
  """benchmarks/<name>.py as a module (the scripts are not a package)."""
  spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return mod


def test_probe_table_reads_curves(tmp_path, capsys):
  probes = _benchmark("probes")
  run = tmp_path / "p1"
  run.mkdir()
  recs = [dict(step=s, kind="train", time=100.0 + 2 * s, total=1.0) for s in range(5, 205, 5)]
  recs.insert(10, dict(step=50, kind="train", time=5000.0, total=1.0))  # a resume: long gap
  recs += [
    dict(step=100, kind="val", rot_err_deg=80.0, rot_err_identity_deg=100.0),
    dict(step=200, kind="val", rot_err_deg=40.0, rot_err_identity_deg=100.0),
  ]
  (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in recs) + "\n{cut")
  rows = probes.read_run(run)
  assert [r["step"] for r in rows] == [100, 200]
  assert rows[-1]["elapsed_s"] < 500  # the restart gap is not counted as training
  probes.main([str(run)])
  out = capsys.readouterr().out
  assert "| p1 | 200 |" in out and "40.0" in out and "100.0" in out
  pytest.importorskip("matplotlib")
  probes.main([str(run), "--plot", str(tmp_path / "curves.png")])
  assert (tmp_path / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
  with pytest.raises(SystemExit, match="no run logged"):
    probes.plot({"p": [dict(step=1, total=1.0)]}, tmp_path / "none.png")


def test_chain_hours_count_session_gaps_at_the_runs_pace(tmp_path, capsys):
  """benchmarks/chain.py: hours from the val stamps at each run's median pace (the steps
  before the first record and a stop between sessions count at that pace), END cuts a run,
  LABEL=MINUTES lengthens the chain, and the last third's best is found per direction."""
  chain = _benchmark("chain")
  run = tmp_path / "a"
  run.mkdir()
  # run a: 1 s/step, a 10-hour stop between steps 2000 and 3000, one replayed record
  recs = [
    dict(step=1000, kind="val", time=1000.0, rot_err_deg=30.0, psnr=12.0),
    dict(step=2000, kind="val", time=2000.0, rot_err_deg=20.0, psnr=13.0),
    dict(step=2000, kind="val", time=2001.0, rot_err_deg=21.0, psnr=13.0),  # a resume replays
    dict(step=3000, kind="val", time=2001.0 + 36000 + 1000, rot_err_deg=19.0, psnr=14.0),
    dict(step=3000, kind="train", time=1.0),
  ]
  (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in recs) + "\n{cut")
  # run b (a val-record file): 2 s/step, used to step 2000 of 3000
  b = tmp_path / "b_val.jsonl"
  b.write_text(
    "\n".join(
      json.dumps(dict(step=s, kind="val", time=2.0 * s, rot_err_deg=v, psnr=p))
      for s, v, p in ((1000, 18.0, 13.5), (2000, 25.0, 12.0), (3000, 10.0, 20.0))
    )
  )
  segments, rows = chain.build_chain([str(run), "gap=30", f"{b}:2000"])
  hours = [s["hours"] for s in segments]
  np.testing.assert_allclose(hours, [3003 / 3600, 0.5, 4000 / 3600], rtol=1e-6)  # 1.001 s/step
  assert [s["label"] for s in segments] == ["a", "gap", "b"]
  assert [r["step"] for r in rows] == [1000, 2000, 3000, 1000, 2000]  # b's 3000 is cut
  assert rows[1]["rot_err_deg"] == 21.0  # the last record of a step wins
  total = sum(hours)  # 2.44 h; last third from 1.63 h: b's two records only
  assert chain.last_third(rows, total, "rot_err_deg") == (19.0, 18.0)
  assert chain.last_third(rows, total, "psnr") == (14.0, 13.5)  # higher is better
  chain.main([str(run), "gap=30", f"{b}:2000"])
  out = capsys.readouterr().out
  assert "| rot_err_deg | 19.0 | 18.0 |" in out and "| gap | 0.83 | 0.50 |" in out
  with pytest.raises(ValueError, match="MINUTES must be a number"):
    chain.parse_segment("x=soon")
  with pytest.raises(ValueError, match=">= 2 validation records"):
    chain.build_chain([f"{b}:1000"])
  with pytest.raises(FileNotFoundError, match="no validation records"):
    chain.build_chain([str(tmp_path / "missing")])
  pytest.importorskip("matplotlib")
  png = chain.plot(segments, rows, ["rot_err_deg", "psnr"], tmp_path / "chain.png", since_h=0.5)
  assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_long_run_stages_share_the_chosen_model_and_add_their_losses():
  from configs import tiny_long

  pose, dense, render = (tiny_long.get_config(s) for s in tiny_long.STAGES)
  chosen = tiny_probe.get_config(tiny_long.CHOSEN + "+pose_only")
  assert pose.loss.to_dict() == chosen.loss.to_dict() and pose.optim.lr == chosen.optim.lr
  assert pose.data.max_joints == 1 and dense.data.max_joints is None
  # one architecture and one EMA setting: each stage starts from the previous one's EMA
  m = loop.model_config(pose)
  assert loop.model_config(dense) == m == loop.model_config(render)
  assert pose.optim.ema_decay == dense.optim.ema_decay == render.optim.ema_decay == 0.999
  assert (m.img_size, m.camera_view_bins_readout, m.conv_stem_base) == (56, "tokens", 32)
  s1 = tiny_stage1.get_config().loss.weights
  for c, rgb in ((dense, 0.0), (render, 1.0)):
    w = c.loss.weights
    assert (w.pose, w.depth, w.joint, w.consist, w.smooth) == (
      s1.pose,
      s1.depth,
      s1.joint,
      s1.consist,
      s1.smooth,
    )
    assert w.pose_object == 3.0 and w.pose_bins == 1.0 and w.rgb == rgb
    assert c.loss.joint.type_balance
  assert render.loss.rgb.lpips_weight == 0.0
  assert dense.train.init_from.endswith("pose") and render.train.init_from.endswith("dense")
  assert (
    pose.train.eval_batches == 60 and tiny_long.get_config(None).total_steps == pose.total_steps
  )
  with pytest.raises(ValueError, match="stage must be one of"):
    tiny_long.get_config("joints")
  v = tiny_long.get_config("dense+viewjoints")
  assert loop.model_config(v).joint_map_frame == "view" and v.loss.to_dict() == dense.loss.to_dict()
  assert loop.model_config(dense).joint_map_frame == "first"
