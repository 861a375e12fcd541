"""A training chain's validation over its cumulative training hours, and its last third.

  python benchmarks/chain.py SEG [SEG ...] [--plot chain.png] [--metric rot_err_deg ...]

A chain is the sequence of runs a model was trained through, each run starting from the one
before (`train.init_from`) or resuming it. Each SEG is one run, in chain order:

  PATH[:END]     PATH is a run's work directory (its metrics.jsonl) or a file of its validation
                 records (docs/results/long_run/*_val.jsonl); END is the last step the chain
                 took from it (the exported step; default: its last record).
  LABEL=MINUTES  a run whose records are gone, known by its training time alone (from RESULTS);
                 it lengthens the chain but draws nothing.

Training time is estimated from the validation records' wall-clock stamps: the median seconds
per step between consecutive records of a run (the lower median) times the steps, so the gaps of a stopped and
resumed run (a session's end, hours long) count as training at the run's own pace, and the
steps before the first record (a fresh run starts at step 0) count at that pace too.

The issue's stopping condition asks whether a chain of at least 12 h shows a validation gain
over its last third. The table gives, per metric, the best value before the last third and the
best value inside it (lowest, or highest for PSNR and type accuracy); `--plot` draws the curves over hours with the run
boundaries and the last third shaded.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

# (key, title, format, lower is better). The default set is the one whose definition has not
# changed along the shipped chain: `pivot_err` and `theta_err_deg` changed their means in
# session 16 (RESULTS session 17), so a chain across that point compares two measures.
METRICS = (
  ("rot_err_deg", "camera rotation error (°)", "{:.1f}", True),
  ("axis_err_deg", "joint axis error (°)", "{:.1f}", True),
  ("depth_absrel", "depth AbsRel", "{:.3f}", True),
  ("psnr", "val PSNR (dB)", "{:.2f}", False),
)
OTHER = {"pivot_err": True, "theta_err_deg": True, "type_acc": False, "centre_err": True}


def parse_segment(spec: str) -> dict:
  """'PATH[:END]' or 'LABEL=MINUTES' -> {label, path | None, end | None, minutes | None}."""
  if "=" in spec:
    label, _, minutes = spec.partition("=")
    try:
      value = float(minutes)
    except ValueError:
      raise ValueError(f"chain: segment {spec!r}: MINUTES must be a number") from None
    if value < 0:
      raise ValueError(f"chain: segment {spec!r}: MINUTES must be >= 0")
    return dict(label=label, path=None, end=None, minutes=value)
  path, end = spec, None
  head, sep, tail = spec.rpartition(":")
  if sep and tail.isdigit():
    path, end = head, int(tail)
  p = Path(path)
  label = p.name.removesuffix("_val.jsonl").removesuffix(".jsonl")
  return dict(label=label, path=p, end=end, minutes=None)


def read_val(path: Path) -> list[dict]:
  """A run's validation records (last record per step wins: a resume replays steps), by step.
  path: a work directory with metrics.jsonl, or a .jsonl file of records."""
  f = path / "metrics.jsonl" if path.is_dir() else path
  if not f.is_file():
    raise FileNotFoundError(f"chain: no validation records at {path}")
  val = {}
  for line in f.read_text().splitlines():
    try:
      r = json.loads(line)
    except json.JSONDecodeError:  # a line cut by a stop
      continue
    if r.get("kind") == "val" and "time" in r:
      val[r["step"]] = r
  if not val:
    raise ValueError(f"chain: {f} holds no validation records with a time stamp")
  return [val[s] for s in sorted(val)]


def segment_rows(records: list[dict], end: int | None) -> tuple[list[dict], float]:
  """-> (records up to `end`, each with 'hours' since the run's step 0; the run's hours to
  `end`). The pace is the median s/step between consecutive records; a run with one record
  has no pace and raises."""
  rows = [r for r in records if end is None or r["step"] <= end]
  if len(rows) < 2:
    raise ValueError("chain: a segment needs >= 2 validation records up to its END for a pace")
  paces = [(b["time"] - a["time"]) / (b["step"] - a["step"]) for a, b in zip(rows, rows[1:])]
  pace = statistics.median_low(paces)  # low: with two gaps, a session stop is one of them
  out, hours = [], rows[0]["step"] * pace / 3600
  for i, r in enumerate(rows):
    if i:
      gap = paces[i - 1]
      # a gap far above the pace is a stop between sessions: count it at the pace
      hours += (gap if gap < 3 * pace else pace) * (r["step"] - rows[i - 1]["step"]) / 3600
    out.append(dict(r, hours=hours))
  last = end if end is not None else rows[-1]["step"]
  return out, hours + (last - rows[-1]["step"]) * pace / 3600


def build_chain(specs: list[str]) -> tuple[list[dict], list[dict]]:
  """-> (segments [{label, start_h, hours}], rows [records with 'chain_h' and 'segment'])."""
  segments, rows, t0 = [], [], 0.0
  for spec in specs:
    seg = parse_segment(spec)
    if seg["path"] is None:
      hours = seg["minutes"] / 60
    else:
      recs, hours = segment_rows(read_val(seg["path"]), seg["end"])
      rows += [dict(r, chain_h=t0 + r["hours"], segment=seg["label"]) for r in recs]
    segments.append(dict(label=seg["label"], start_h=t0, hours=hours))
    t0 += hours
  return segments, rows


def lower_is_better(key: str) -> bool:
  known = {k: low for k, _, _, low in METRICS} | OTHER
  return known.get(key, True)


def last_third(rows: list[dict], total_h: float, key: str) -> tuple[float | None, float | None]:
  """(best value before the chain's last third, best inside it) of the metric `key`."""
  cut = total_h * 2 / 3
  best = min if lower_is_better(key) else max
  before = [r[key] for r in rows if key in r and r["chain_h"] < cut]
  inside = [r[key] for r in rows if key in r and r["chain_h"] >= cut]
  return (best(before) if before else None, best(inside) if inside else None)


def plot(segments, rows, keys, out, since_h: float = 0.0) -> Path:
  """Each metric's curve over cumulative hours (one colour a run, grey lines at run starts),
  the chain's last third shaded, from hour `since_h` on (the first stages' errors dwarf the
  rest)."""
  try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
  except ImportError:
    raise SystemExit("chain --plot needs matplotlib: pip install -e '.[dev]'") from None
  total = segments[-1]["start_h"] + segments[-1]["hours"]
  titles = {k: t for k, t, _, _ in METRICS}
  ncol = min(3, len(keys))
  nrow = -(-len(keys) // ncol)
  fig, axes = plt.subplots(nrow, ncol, figsize=(4.8 * ncol, 3.4 * nrow), squeeze=False)
  for ax in axes.flat[len(keys) :]:
    ax.set_visible(False)
  for ax, key in zip(axes.flat, keys):
    for seg in segments:
      pts = [
        (r["chain_h"], r[key])
        for r in rows
        if r["segment"] == seg["label"] and key in r and r["chain_h"] >= since_h
      ]
      if pts:
        ax.plot(*zip(*pts), marker=".", ms=3, lw=1.2, label=seg["label"])
      if seg["start_h"] >= since_h:
        ax.axvline(seg["start_h"], color="0.8", lw=0.6)
    ax.axvspan(total * 2 / 3, total, color="tab:orange", alpha=0.12, lw=0)
    ax.set_title(titles.get(key, key) + " (shaded: last third)", fontsize=9)
    ax.set_xlabel("cumulative training hours")
    ax.set_xlim(since_h, total)
    ax.grid(alpha=0.3)
  axes.flat[0].legend(fontsize=6, ncol=2)
  fig.tight_layout()
  out = Path(out)
  fig.savefig(out, dpi=110)
  plt.close(fig)
  return out


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  p.add_argument("segments", nargs="+", help="PATH[:END] or LABEL=MINUTES, in chain order")
  p.add_argument("--metric", action="append", default=None, help="a validation key (repeatable)")
  p.add_argument("--plot", default=None, help="also draw the curves into this PNG")
  p.add_argument("--since", type=float, default=0.0, help="plot from this hour on (default 0)")
  args = p.parse_args(argv)
  segments, rows = build_chain(args.segments)
  keys = args.metric or [k for k, _, _, _ in METRICS if any(k in r for r in rows)]
  total = segments[-1]["start_h"] + segments[-1]["hours"]
  print("| run | starts at h | hours |")
  print("|---|---|---|")
  for s in segments:
    print(f"| {s['label']} | {s['start_h']:.2f} | {s['hours']:.2f} |")
  print(f"\nchain: {total:.2f} h; last third from {total * 2 / 3:.2f} h\n")
  print("| metric | best before the last third | best in the last third |")
  print("|---|---|---|")
  fmt = {k: f for k, _, f, _ in METRICS}
  for key in keys:
    before, inside = last_third(rows, total, key)
    f = fmt.get(key, "{:.4g}")
    cells = [f.format(v) if v is not None else "–" for v in (before, inside)]
    print(f"| {key} | {cells[0]} | {cells[1]} |")
  if args.plot:
    print(f"\nwrote {plot(segments, rows, keys, args.plot, args.since)}")


if __name__ == "__main__":
  main()
