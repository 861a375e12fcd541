"""The oracle's per-pixel discs re-rendered at an input camera: from that view's own discs and
from all input views of its state (benchmarks/RESULTS.md, session 5, oracle seen-pixel PSNR).

  python benchmarks/diagnostics/oracle_self.py EVAL_STORE OBJECT_INDEX
"""

import sys

import numpy as np

from artsplat_jax.data import pipeline, store
from artsplat_jax.infer.oracle import ORACLE_EPS2D, oracle_predictions
from artsplat_jax.infer.rendering import render_gaussians

root = sys.argv[1]
k = int(sys.argv[2])
names = store.read_manifest(root)["splits"]["test"]
ex = pipeline.load_eval_example(root, names[k], split="test")
pr = oracle_predictions(ex)
G = pr["gaussians"]
valid = pr["valid"]


def sub(sel):
  m = valid & sel
  return {kk: np.asarray(v)[m] for kk, v in G.items()}


def p(a, b, m=None):
  e = ((np.asarray(a, np.float64) - b) ** 2).mean(-1)
  return -10 * np.log10(e[m].mean() if m is not None else e.mean())


S, V = valid.shape[:2]
idx_s, idx_v = np.meshgrid(np.arange(S), np.arange(V), indexing="ij")
for s in range(1):
  for v in range(V):
    own = np.zeros(valid.shape, bool)
    own[s, v] = True
    st = np.zeros(valid.shape, bool)
    st[s] = True
    for name, sel in (("own view", own), ("own state", st)):
      r = render_gaussians(
        sub(sel),
        ex["extrinsics"][s, v : v + 1],
        ex["intrinsics"][s, v : v + 1],
        112,
        112,
        eps2d=ORACLE_EPS2D,
      )
      print(
        f"s{s} v{v} {name}: PSNR {p(r['color'][0], ex['images'][s, v]):.2f} fg {p(r['color'][0], ex['images'][s, v], ex['mask'][s, v]):.2f}"
      )
