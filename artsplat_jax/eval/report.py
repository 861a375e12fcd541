"""Evaluation reports: JSON (per object + aggregates) and a markdown table beside the paper's.

Units: our CD values are squared distances in normalized scene units (the canonical frame of
camera 0 scaled by r̄; the object spans about 1/2.5 of that unit) and Pos is in normalized units;
the paper follows ScrewSplat's scaled scene units, so compare the paper rows only roughly.
"""

from __future__ import annotations

import math
from pathlib import Path

from artsplat_jax import io_json

__all__ = ["PAPER_ROWS", "markdown_table", "write_report"]

_COLS = ("cd_w", "cd_s", "cd_m", "ang", "pos", "psnr", "psnr_seen", "ssim", "rot", "rot_identity")
_HEAD = (
  "CD-w", "CD-s", "CD-m", "Ang_m", "Pos_m", "PSNR", "PSNR seen", "SSIM", "Rot (°)", "Rot, identity",
)  # fmt: skip
# the paper has no seen-pixel PSNR and no camera error; Rot, identity: the guess "every input
# camera is camera 0" (protocol.camera_metrics)
_PAPER_COLS = ("cd_w", "cd_s", "cd_m", "ang", "pos", "psnr", "ssim")

# Table 1 of the paper (PartNet-Mobility, 8 input views): split -> method -> metrics.
PAPER_ROWS = {
  "single-joint": {
    "PARIS": (0.022, 0.029, 0.294, 55.96, 0.166, 20.51, 0.909),
    "DTA": (0.004, 0.008, 0.145, 33.79, 2.305, 20.23, 0.822),
    "ArtGS": (0.013, 0.010, 0.102, 64.67, 1.165, 28.01, 0.924),
    "ReArtGS": (0.045, 0.129, 0.443, 47.87, 1.993, 23.44, 0.865),
    "ScrewSplat": (0.036, 0.039, 0.301, 26.27, 2.401, 22.93, 0.918),
    "ArtSplat (paper)": (0.031, 0.023, 0.028, 6.65, 0.436, 28.70, 0.941),
  },
  "multi-joint": {
    "PARIS": (0.017, 0.029, 0.335, 53.08, 0.221, 20.03, 0.913),
    "DTA": (0.025, 0.053, 0.527, 44.48, 22.790, 19.56, 0.813),
    "ArtGS": (0.096, 0.102, 0.782, 49.31, 1.825, 25.21, 0.893),
    "ScrewSplat": (0.035, 0.044, 0.405, 46.78, 3.368, 23.49, 0.912),
    "ArtSplat (paper)": (0.034, 0.024, 0.030, 5.79, 0.864, 26.30, 0.921),
  },
}


def _fmt(v, col):
  if v is None or (isinstance(v, float) and not math.isfinite(v)):
    return "–"
  if col in ("cd_w", "cd_s", "cd_m"):
    return f"{v:.4f}"
  if col == "ssim":
    return f"{v:.3f}"
  if col == "pos":
    return f"{v:.3f}"
  return f"{v:.2f}"


def markdown_table(aggregates: dict, label: str = "ours") -> str:
  """Markdown: per split the paper's rows, then ours (+ part-count accuracy and timing)."""
  lines = [
    "| Split | Method | " + " | ".join(_HEAD) + " | #parts right | s/object |",
    "|---|---|" + "---|" * (len(_HEAD) + 2),
  ]
  for split in ("single-joint", "multi-joint"):
    for name, vals in PAPER_ROWS[split].items():
      row = dict(zip(_PAPER_COLS, vals))
      lines.append(
        f"| {split} | {name} | " + " | ".join(_fmt(row.get(c), c) for c in _COLS) + " | – | – |"
      )
    if split in aggregates:
      a = aggregates[split]
      t = a.get("time_reconstruct", float("nan"))
      lines.append(
        f"| {split} | **{label}** ({a['objects']} obj) | "
        + " | ".join(_fmt(a.get(c), c) for c in _COLS)
        + f" | {100 * a['count_accuracy']:.0f}% | {t:.2f} |"
      )
  return "\n".join(lines) + "\n"


def write_report(out_dir, results: dict, label: str = "ours", meta: dict | None = None) -> dict:
  """Write results.json and results.md into out_dir; returns their paths."""
  out_dir = Path(out_dir)
  out_dir.mkdir(parents=True, exist_ok=True)
  payload = dict(meta or {}, label=label, **results)
  jpath = out_dir / "results.json"
  io_json.write(jpath, payload)
  md = [f"# Evaluation: {label}\n"]
  if meta:
    md += [f"- {k}: {v}" for k, v in meta.items()] + [""]
  md.append(markdown_table(results["aggregates"], label))
  md.append(
    "\nOur CD is squared, in normalized units (camera-0 frame / r̄); Pos in normalized "
    "units. Paper rows use ScrewSplat's scene units: compare roughly.\n"
  )
  md.append(
    "\n## Per object\n\n| object | #GT | #pred | Ang | Pos | CD-m | PSNR | PSNR seen | "
    "SSIM | Rot (°) | warnings |\n|---|---|---|---|---|---|---|---|---|---|---|"
  )
  for r in results["objects"]:
    md.append(
      f"| {r['name']} | {r['n_gt']} | {r['n_pred']} | {_fmt(r['ang'], 'ang')} | "
      f"{_fmt(r['pos'], 'pos')} | {_fmt(r.get('cd_m'), 'cd_m')} | "
      f"{_fmt(r['psnr'], 'psnr')} | {_fmt(r.get('psnr_seen'), 'psnr')} | "
      f"{_fmt(r['ssim'], 'ssim')} | {_fmt(r.get('rot'), 'rot')} | "
      f"{len(r.get('warnings', []))} |"
    )
  mpath = out_dir / "results.md"
  mpath.write_text("\n".join(md) + "\n")
  return dict(json=str(jpath), markdown=str(mpath))
