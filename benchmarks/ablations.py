"""The paper's ablations (Table 4) as a cheap CPU probe at tiny scale.

  JAX_PLATFORMS=cpu python benchmarks/ablations.py --out docs/results/ablations
  # one variant, another seed, more steps:
  JAX_PLATFORMS=cpu python benchmarks/ablations.py --variants no_csa --seeds 1 --stage1 400

Every variant is the experiment config of the same name (`configs/ablation_*.py`, the full tiny
model for `full`), shrunk to what 2 CPU cores finish in minutes: the tiny model (width 128,
4 layers) at `--size`² from scratch, S = 2 states × `--views` views, batch 1, lr 1e-3 → 1e-4,
LPIPS off (MSE only in the rendering loss). Two-stage variants train `--stage1` steps without
and `--stage2` steps with the rendering loss (parameters carried over, fresh optimizer, as
`train.init_from` does); `single_stage` trains `--stage1 + --stage2` steps with it throughout.

Training cycles a fixed pool of `--fit` procedural examples (fixed states and views; the same
pool for every variant), so the probe measures how well each architecture/schedule *fits* the
joint map in a fixed budget ("fit" columns), not what it learns of the task: at this budget no
variant generalises (the "held-out" columns, `--heldout` examples of unseen objects, are
reported so that nobody mistakes the fit for it). The paper's ablations are held-out numbers
after full training; running those configs with train.py is the real experiment.

Writes `<out>/<variant>_s<seed>.json` (all validation metrics, loss curves, times) and prints
a markdown table (means over seeds) that RESULTS.md quotes. A finished run is not redone
(`--force` redoes it), so an interrupted sweep resumes.
"""

import argparse
import importlib
import json
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

VARIANTS = {
  "full": "tiny_stage1",
  "no_csa": "ablation_no_csa",
  "no_state_token": "ablation_no_state_token",
  "single_branch": "ablation_single_branch",
  "single_stage": "ablation_single_stage",
}
# Columns of the printed table: (metric key, header, format)
COLUMNS = (
  ("pose", "pose loss", "{:.3f}"),
  ("type_acc", "type acc", "{:.3f}"),
  ("axis_err_deg", "axis err °", "{:.1f}"),
  ("pivot_err", "pivot err", "{:.3f}"),
  ("theta_err_deg", "θ err °", "{:.1f}"),
  ("depth_absrel", "depth AbsRel", "{:.3f}"),
  ("psnr", "PSNR (input views)", "{:.2f}"),
)


def probe_config(variant, args, seed, *, rgb):
  """The variant's experiment config shrunk to the probe (see module docstring)."""
  c = importlib.import_module(f"configs.{VARIANTS[variant]}").get_config()
  over = dict(c.model.overrides)
  over["img_size"] = args.size
  c.model.overrides = over
  c.data.kind = "procedural"
  c.data.height = c.data.width = args.size
  c.data.views = args.views
  c.data.batch_size = 1
  c.data.num_examples = args.fit
  c.data.num_val_examples = args.heldout
  c.data.num_threads = 1
  c.data.seed = args.data_seed
  c.seed = seed
  c.optim.lr, c.optim.end_lr = args.lr, args.lr / 10
  c.optim.warmup_steps = 20 if args.stage1 > 40 else 1
  c.loss.weights.rgb = 1.0 if rgb else 0.0
  c.loss.rgb.lpips_weight = 0.0
  c.train.init_from = ""
  c.train.eval_every = 0
  return c


def _pool(c, split, n, mesh):
  """The first n batches of `split`, on the device once (every step and eval reuses them)."""
  from artsplat_jax.train import data as data_lib
  from artsplat_jax.train import sharding as sh

  it = data_lib.make_iterator(c.data, split, process_index=0, process_count=1)
  return [sh.to_global(next(it), mesh) for _ in range(n)]


def _train(setup, state, pool, n, curve):
  import jax

  for i in range(n):
    state, m = setup.step_fn(state, pool[i % len(pool)], None)
    m = jax.device_get(m)
    curve.append(
      {k: round(float(m[k]), 5) for k in ("total", "joint", "pose", "depth", "rgb") if k in m}
    )
  return state


def _evaluate(setup, state, pool):
  import jax

  acc = None
  for b in pool:
    m = {k: float(v) for k, v in jax.device_get(setup.eval_fn(state.params, b, None)).items()}
    acc = m if acc is None else {k: acc[k] + m[k] for k in acc}
  return {k: v / len(pool) for k, v in acc.items()}


def run_variant(variant, seed, args):
  import jax

  from artsplat_jax.train import loop
  from artsplat_jax.train import sharding as sh

  mesh = sh.make_mesh(1, 1, devices=jax.devices()[:1])
  single = variant == "single_stage"
  n1 = args.stage1 + args.stage2 if single else args.stage1
  c1 = probe_config(variant, args, seed, rgb=single)
  c1.total_steps = n1
  fit, held = _pool(c1, "train", args.fit, mesh), _pool(c1, "val", args.heldout, mesh)
  t0 = time.perf_counter()
  s1 = loop.build(c1, mesh)
  curve = []
  state = _train(s1, s1.state, fit, n1, curve)
  setup = s1
  if not single and args.stage2:
    c2 = probe_config(variant, args, seed, rgb=True)
    c2.total_steps = args.stage2
    c2.optim.warmup_steps = 5 if args.stage2 > 10 else 1
    setup = loop.build(c2, mesh)
    state = _train(setup, setup.state.replace(params=state.params), fit, args.stage2, curve)
  train_s = time.perf_counter() - t0
  return dict(
    variant=variant,
    seed=seed,
    config=VARIANTS[variant],
    args=vars(args),
    train_s=round(train_s, 1),
    fit=_evaluate(setup, state, fit),
    heldout=_evaluate(setup, state, held),
    curve=curve,
    date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
  )


def _mean_sd(xs, fmt):
  """'m' for one run, 'm±sd' (sample standard deviation over seeds) for several."""
  m = fmt.format(statistics.mean(xs))
  return m if len(xs) < 2 else m + "±" + fmt.format(statistics.stdev(xs))


def table(results, variants):
  """Markdown table: per variant, fit / held-out metrics (mean±sd over the seeds run)."""
  rows = [
    "| variant | " + " | ".join(f"{h} fit / held-out" for _, h, _ in COLUMNS) + " | runs |",
    "|---|" + "---|" * (len(COLUMNS) + 1),
  ]
  for v in variants:
    rs = [r for r in results if r["variant"] == v]
    if not rs:
      continue
    cells = []
    for key, _, fmt in COLUMNS:
      f = [r["fit"].get(key, float("nan")) for r in rs]
      h = [r["heldout"].get(key, float("nan")) for r in rs]
      cells.append(_mean_sd(f, fmt) + " / " + _mean_sd(h, fmt))
    rows.append(f"| {v} | " + " | ".join(cells) + f" | {len(rs)} |")
  return "\n".join(rows)


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--variants", default=",".join(VARIANTS))
  p.add_argument("--seeds", default="0", help="comma-separated model seeds")
  p.add_argument("--size", type=int, default=56)
  p.add_argument("--views", type=int, default=4)
  p.add_argument("--fit", type=int, default=8, help="fixed training examples (cycled)")
  p.add_argument("--heldout", type=int, default=8, help="examples of unseen objects")
  p.add_argument("--stage1", type=int, default=300)
  p.add_argument("--stage2", type=int, default=100)
  p.add_argument("--lr", type=float, default=1e-3)
  p.add_argument("--data-seed", type=int, default=0)
  p.add_argument("--out", default="docs/results/ablations")
  p.add_argument("--force", action="store_true")
  args = p.parse_args(argv)
  variants = [v.strip() for v in args.variants.split(",") if v.strip()]
  bad = [v for v in variants if v not in VARIANTS]
  if bad:
    p.error(f"--variants: unknown {bad}; choose from {list(VARIANTS)}")
  out = Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  results = []
  for seed in [int(s) for s in args.seeds.split(",")]:
    for v in variants:
      path = out / f"{v}_s{seed}.json"
      if path.exists() and not args.force:
        results.append(json.loads(path.read_text()))
        print(f"[ablations] {v} seed {seed}: done before ({path})", flush=True)
        continue
      print(f"[ablations] {v} seed {seed}: training", flush=True)
      r = run_variant(v, seed, args)
      path.write_text(json.dumps(r, separators=(",", ":")))
      results.append(r)
      print(
        f"[ablations] {v} seed {seed}: {r['train_s']} s, fit "
        + ", ".join(f"{k} {r['fit'][k]:.3f}" for k, _, _ in COLUMNS if k in r["fit"]),
        flush=True,
      )
  print(table(results, variants))


if __name__ == "__main__":
  main()
