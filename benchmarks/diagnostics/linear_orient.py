"""Is per-frame object-frame orientation predictable from a 14x14 thumbnail? Ridge regression
on a store's train split (fit: views 0-39, held out: views 40-47 of the same objects/states).

  python benchmarks/diagnostics/linear_orient.py /work/data_cache/fit8
"""

import sys

import jax.numpy as jnp
import numpy as np

from artsplat_jax import geometry as g
from artsplat_jax.data import store

root = sys.argv[1]
names = store.read_manifest(root)["splits"]["train"]
X, Y, VW = [], [], []
for n in names:
  rec = store.ObjectRecord(root, n)
  for s in range(0, rec.num_states, 4):
    for v in range(rec.num_views):
      f = rec.read_frame(s, v)
      img = np.asarray(f["rgb"], np.float32) / (255.0 if f["rgb"].dtype == np.uint8 else 1.0)
      th = img.reshape(14, 8, 14, 8, 3).mean((1, 3))
      X.append(th.ravel())
      VW.append(v)
      R = rec.extrinsics[s, v][:3, :3]
      q = np.asarray(g.wxyz_to_xyzw(g.rotmat_to_quat(jnp.asarray(R, jnp.float32))))
      Y.append(q)
X, Y, VW = np.array(X), np.array(Y), np.array(VW)
tr, te = VW < 40, VW >= 40
mu = X[tr].mean(0)
Xc = X - mu
for lam in (1.0, 10.0, 100.0):
  A = Xc[tr]
  W = np.linalg.solve(A.T @ A + lam * np.eye(A.shape[1]), A.T @ (Y[tr] - Y[tr].mean(0)))
  P = Xc[te] @ W + Y[tr].mean(0)
  print(
    f"lam {lam}: L1 ridge {np.abs(P - Y[te]).mean():.4f}  constant(median) {np.abs(np.median(Y[tr], 0) - Y[te]).mean():.4f}"
  )


def ang(P, Q):
  P = P / np.linalg.norm(P, axis=-1, keepdims=True)
  return np.degrees(2 * np.arccos(np.clip(np.abs((P * Q).sum(-1)), 0, 1))).mean()


print(
  "mean angle ridge",
  ang(P, Y[te]),
  "constant",
  ang(np.tile(np.median(Y[tr], 0), (te.sum(), 1)), Y[te]),
)
# nearest neighbour on thumbnails (memorization upper bound within the same objects)
d = ((X[te][:, None] - X[tr][None]) ** 2).sum(-1)
nn = d.argmin(1)
print("NN L1", np.abs(Y[tr][nn] - Y[te]).mean(), "NN angle", ang(Y[tr][nn], Y[te]))
