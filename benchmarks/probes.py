"""Summarize learning probes (configs/tiny_probe.py runs): validation curves and a table.

  python benchmarks/probes.py runs/probe_a runs/probe_b ... [--every 500]
  python benchmarks/probes.py runs/probe_a runs/probe_b --plot curves.png   # + the curves

Reads each work directory's metrics.jsonl (written by train.py) and prints, per probe, the
validation metrics over steps and elapsed training time: camera rotation error beside the
identity guess (the constant a camera head that learned nothing predicts), axis error, type
accuracy (and, for runs since session 16, its recall on the GT revolute / prismatic pixels) and
depth AbsRel. Elapsed time is wall-clock between logged records, summed over
restarts (a resumed run's replayed steps are counted once, from the last record per step).
`--plot` also draws the curves (matplotlib, in the `dev` extra): camera rotation error with the
identity guess dashed, axis error and depth AbsRel, over steps.
"""

import argparse
import json
from pathlib import Path

COLUMNS = (
  ("rot_err_deg", "rot°", "{:.1f}"),
  ("rot_err_identity_deg", "id°", "{:.1f}"),
  ("centre_err", "centre", "{:.2f}"),
  ("axis_err_deg", "axis°", "{:.1f}"),
  ("type_acc", "type", "{:.2f}"),
  ("type_recall_revolute", "rev type", "{:.2f}"),  # logged since session 16
  ("type_recall_prismatic", "pri type", "{:.2f}"),
  ("theta_err_deg", "θ°", "{:.1f}"),
  ("depth_absrel", "AbsRel", "{:.3f}"),
  ("pose", "pose", "{:.3f}"),
)


def read_run(workdir):
  """-> (config arg or name, [val records sorted by step, each with 'elapsed_s'])."""
  path = Path(workdir) / "metrics.jsonl"
  if not path.is_file():
    raise FileNotFoundError(f"probes: no metrics.jsonl in {workdir}")
  train, val = {}, {}
  for line in path.read_text().splitlines():
    try:
      r = json.loads(line)
    except json.JSONDecodeError:  # a line cut by a stop: skip it
      continue
    if r.get("kind") == "train":
      train[r["step"]] = r
    elif r.get("kind") == "val":
      val[r["step"]] = r
  # elapsed training time: sum of gaps between consecutive logged train steps, where the gap
  # is short enough to be one run (a restart's gap is replaced by the median step gap)
  steps = sorted(train)
  gaps = [(b, train[b]["time"] - train[a]["time"], b - a) for a, b in zip(steps, steps[1:])]
  per_step = sorted(g / n for _, g, n in gaps if n > 0) or [0.0]
  med = per_step[len(per_step) // 2]
  elapsed, acc = {steps[0]: 0.0} if steps else {}, 0.0
  for b, g, n in gaps:
    acc += g if g < 20 * med * n else med * n
    elapsed[b] = acc
  out = []
  for s in sorted(val):
    near = max((t for t in elapsed if t <= s), default=None)
    out.append(dict(val[s], elapsed_s=elapsed.get(near, 0.0)))
  return out


PLOTTED = (
  ("rot_err_deg", "camera rotation error (°)"),
  ("axis_err_deg", "joint axis error (°)"),
  ("depth_absrel", "depth AbsRel"),
)


def plot(runs: dict, out) -> Path:
  """Draw each run's validation curves (runs: label -> read_run rows) into the PNG `out`: one
  panel per PLOTTED metric that some run logged, over training steps."""
  try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
  except ImportError:
    raise SystemExit("probes --plot needs matplotlib: pip install -e '.[dev]'") from None
  shown = [(k, t) for k, t in PLOTTED if any(k in r for rows in runs.values() for r in rows)]
  if not shown:
    raise SystemExit(f"probes --plot: no run logged any of {[k for k, _ in PLOTTED]}")
  fig, axes = plt.subplots(1, len(shown), figsize=(4.8 * len(shown), 3.6), squeeze=False)
  for ax, (key, title) in zip(axes[0], shown):
    for label, rows in runs.items():
      pts = [(r["step"], r[key]) for r in rows if key in r]
      if pts:
        (line,) = ax.plot(*zip(*pts), label=label, lw=1.4)
        if key == "rot_err_deg":
          ident = [
            (r["step"], r["rot_err_identity_deg"]) for r in rows if "rot_err_identity_deg" in r
          ]
          if ident:
            ax.plot(*zip(*ident), ls="--", lw=0.9, color=line.get_color(), alpha=0.6)
    ax.set_title(title + (" (dashed: identity guess)" if key == "rot_err_deg" else ""), fontsize=9)
    ax.set_xlabel("step")
    ax.grid(alpha=0.3)
  axes[0][0].legend(fontsize=7)
  fig.tight_layout()
  out = Path(out)
  fig.savefig(out, dpi=110)
  plt.close(fig)
  return out


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  p.add_argument("runs", nargs="+")
  p.add_argument("--every", type=int, default=0, help="only val steps divisible by this")
  p.add_argument("--plot", default=None, help="also draw the curves into this PNG")
  args = p.parse_args(argv)
  if args.plot:
    print(f"wrote {plot({Path(r).name: read_run(r) for r in args.runs}, args.plot)}")
  head = "| probe | step | train min | " + " | ".join(c[1] for c in COLUMNS) + " |"
  print(head)
  print("|" + "---|" * (3 + len(COLUMNS)))
  for run in args.runs:
    for r in read_run(run):
      if args.every and r["step"] % args.every:
        continue
      cells = [c[2].format(r[c[0]]) if c[0] in r else "–" for c in COLUMNS]
      print(
        f"| {Path(run).name} | {r['step']} | {r['elapsed_s'] / 60:.0f} | "
        + " | ".join(cells)
        + " |"
      )


if __name__ == "__main__":
  main()
