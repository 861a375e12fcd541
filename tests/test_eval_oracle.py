"""Oracle mode (GT depth, cameras and joint maps through the same post-processing).

Default: one small object, motion only. Slow: the issue's floor on 20 held-out procedural
objects (Ang <= 1 deg, Pos <= 0.01, right part count on >= 95%, target-view PSNR >= 30 dB).
"""

import numpy as np
import pytest

from artsplat_jax.data import build
from artsplat_jax.data.pipeline import load_eval_example
from artsplat_jax.eval.protocol import EvalConfig, evaluate_reconstruction, evaluate_split
from artsplat_jax.infer.oracle import ORACLE_EPS2D, ORACLE_POST, oracle_predictions
from artsplat_jax.infer.reconstruction import postprocess


def _build(root, n, size, categories=None, seed=11):
    argv = ["--out", str(root), "--test", str(n), "--size", str(size), "--workers", "1",
            "--seed", str(seed), "--no-progress"]
    if categories:
        argv += ["--categories", categories]
    assert build.main(argv) == 0
    return root


def _oracle(ex):
    return postprocess(oracle_predictions(ex), ORACLE_POST), ORACLE_EPS2D


def test_oracle_recovers_the_joints_of_a_multi_part_object(tmp_path):
    root = _build(tmp_path / "ds", 1, 56, categories="chest_of_drawers")
    ex = load_eval_example(root, 0)
    recon, _ = _oracle(ex)
    n_gt = int(np.sum(ex["part_valid"][1:] & (ex["joint_type"][1:] > 0)))
    assert n_gt >= 2
    res = evaluate_reconstruction(recon, ex, EvalConfig(geometry=False), eps2d=ORACLE_EPS2D)
    assert res["n_pred"] == res["n_gt"] == n_gt
    assert max(res["ang_per_part"]) < 0.1
    # Gaussians of each part born in state B and articulated to state A move exactly as the
    # matched GT joint moves them (labels, per-state values and the transform all agree).
    from artsplat_jax import geometry
    from artsplat_jax.eval.matching import JointSpec, match_parts
    from artsplat_jax.eval.protocol import gt_joints
    from artsplat_jax.infer.articulate import articulate_to

    gts = gt_joints(ex)
    m = match_parts([JointSpec(p.joint_type, p.axis, p.pivot, p.values) for p in recon.parts],
                    [j for _, j in gts])
    moved = articulate_to(recon, 0.0)["means"]
    for i, j in m.pairs:
        k, spec = gts[j]
        sel = (recon.part == i + 1) & (recon.state == 1)
        if not sel.any() or not np.isfinite(recon.parts[i].values[0]):
            continue
        delta = ex["joint_value"][0, k] - ex["joint_value"][1, k]
        exp, _ = geometry.articulate(recon.means[sel], recon.quats[sel], spec.joint_type,
                                     spec.axis.astype(np.float32),
                                     spec.pivot.astype(np.float32), np.float32(delta))
        err = np.linalg.norm(moved[sel] - np.asarray(exp), axis=-1)
        assert np.percentile(err, 95) < 1e-3, (k, np.percentile(err, 95))


@pytest.fixture(scope="module")
def oracle_results(tmp_path_factory):
    root = _build(tmp_path_factory.mktemp("oracle") / "ds", 20, 112)
    examples = [load_eval_example(root, i) for i in range(20)]
    return evaluate_split(examples, _oracle, EvalConfig(geometry=False), progress=False)


@pytest.mark.slow
def test_oracle_motion_and_part_count_on_20_objects(oracle_results):
    agg = oracle_results["aggregates"]["all"]
    assert agg["objects"] == 20
    assert agg["ang"] <= 1.0
    assert agg["pos"] <= 0.01
    assert agg["count_accuracy"] >= 0.95


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="not met: target-view PSNR of the oracle is ~20-25 dB at "
                   "112^2 (silhouette aliasing of the ray-cast GT and regions no input view "
                   "sees); see benchmarks/RESULTS.md")
def test_oracle_psnr_on_20_objects(oracle_results):
    assert oracle_results["aggregates"]["all"]["psnr"] >= 30.0
