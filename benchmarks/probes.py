"""Summarize learning probes (configs/tiny_probe.py runs): validation curves and a table.

  python benchmarks/probes.py runs/probe_a runs/probe_b ... [--every 500] [--markdown]

Reads each work directory's metrics.jsonl (written by train.py) and prints, per probe, the
validation metrics over steps and elapsed training time: camera rotation error beside the
identity guess (the constant a camera head that learned nothing predicts), axis error, type
accuracy and depth AbsRel. Elapsed time is wall-clock between logged records, summed over
restarts (a resumed run's replayed steps are counted once, from the last record per step).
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


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  p.add_argument("runs", nargs="+")
  p.add_argument("--every", type=int, default=0, help="only val steps divisible by this")
  args = p.parse_args(argv)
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
