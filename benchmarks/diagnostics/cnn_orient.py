"""Can a small CNN tell, from one 56² frame, where the camera sits in the object's frame, on
objects it never saw? (The tiny model's `objframe` camera path needs exactly that.)

Trains a 4-layer conv net on the train split of a store (every 4th state, all views) to classify
the camera's azimuth (36 bins of 10°) and elevation (9 bins of 10°) in the object frame, then
reports on the val split's objects: absolute rotation error of the camera built from the
predicted bin centres (look-at, no roll, as the data's cameras), the relative rotation error of
frame pairs (what the model's rot_err_deg measures), and the same for the most frequent bins.

  python benchmarks/diagnostics/cnn_orient.py /work/data_cache/proc112 [--steps 3000]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from artsplat_jax.data import cameras, store

AZ_BINS, EL_BINS = 36, 9


def load(root, split, state_step):
  names = store.read_manifest(root)["splits"][split]
  X, AZ, EL, R, OBJ = [], [], [], [], []
  for oi, n in enumerate(names):
    rec = store.ObjectRecord(root, n)
    for s in range(0, rec.num_states, state_step):
      for v in range(rec.num_views):
        f = rec.read_frame(s, v)
        img = np.asarray(f["rgb"], np.float32) / (255.0 if f["rgb"].dtype == np.uint8 else 1.0)
        H = img.shape[0]
        k = H // 56
        X.append(img[: 56 * k, : 56 * k].reshape(56, k, 56, k, 3).mean((1, 3)))
        E = rec.extrinsics[s, v]
        c = -E[:3, :3].T @ E[:3, 3]  # camera centre in the object frame
        AZ.append(np.degrees(np.arctan2(c[1], c[0])))
        EL.append(np.degrees(np.arcsin(c[2] / np.linalg.norm(c))))
        R.append(E[:3, :3])
        OBJ.append(oi * 1000 + s)
  return (np.stack(X), np.array(AZ), np.array(EL), np.stack(R), np.array(OBJ))


def bins(az, el):
  a = np.floor((az + 180.0) / 10.0).astype(int) % AZ_BINS
  e = np.clip(np.floor(el / 10.0).astype(int), 0, EL_BINS - 1)
  return a, e


def init(key):
  chans = [3, 32, 64, 128, 128]
  ps = []
  for i in range(4):
    key, k = jax.random.split(key)
    fan = 9 * chans[i]
    ps.append(
      (
        jax.random.normal(k, (3, 3, chans[i], chans[i + 1])) * np.sqrt(2 / fan),
        jnp.zeros(chans[i + 1]),
      )
    )
  key, k1, k2 = jax.random.split(key, 3)
  ps.append((jax.random.normal(k1, (128 * 16, 256)) * np.sqrt(2 / 2048), jnp.zeros(256)))
  ps.append((jax.random.normal(k2, (256, AZ_BINS + EL_BINS)) * 0.01, jnp.zeros(AZ_BINS + EL_BINS)))
  return ps


def forward(ps, x):
  for w, b in ps[:4]:
    x = jax.lax.conv_general_dilated(
      x, w, (2, 2), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC")
    )
    x = jax.nn.relu(x + b)
  x = x.reshape(x.shape[0], -1)  # 4 x 4 x 128: keeps where things are in the frame
  x = jax.nn.relu(x @ ps[4][0] + ps[4][1])
  return x @ ps[5][0] + ps[5][1]


def loss_fn(ps, x, a, e):
  lo = forward(ps, x)
  la = optax.softmax_cross_entropy_with_integer_labels(lo[:, :AZ_BINS], a)
  le = optax.softmax_cross_entropy_with_integer_labels(lo[:, AZ_BINS:], e)
  return (la + le).mean()


def rot_from_bins(a, e):
  az = -180.0 + (a + 0.5) * 10.0
  el = (e + 0.5) * 10.0
  return cameras.look_at(el, az, 1.0)[:, :3, :3]


def angle(Ra, Rb):
  c = (np.trace(np.einsum("nij,nkj->nik", Ra, Rb), axis1=1, axis2=2) - 1) / 2
  return np.degrees(np.arccos(np.clip(c, -1, 1)))


def report(name, Rp, Rg, obj):
  absolute = angle(Rp, Rg).mean()
  rel = []
  for o in np.unique(obj):
    idx = np.nonzero(obj == o)[0]
    i0, rest = idx[0], idx[1:]
    Pp = np.einsum("nij,jk->nik", Rp[rest], Rp[i0].T)
    Pg = np.einsum("nij,jk->nik", Rg[rest], Rg[i0].T)
    rel.append(angle(Pp, Pg))
  ident = []
  for o in np.unique(obj):
    idx = np.nonzero(obj == o)[0]
    Pg = np.einsum("nij,jk->nik", Rg[idx[1:]], Rg[idx[0]].T)
    ident.append(angle(np.broadcast_to(np.eye(3), Pg.shape), Pg))
  print(
    f"{name}: absolute {absolute:.1f} deg, relative to the first view {np.concatenate(rel).mean():.1f}"
    f" deg (identity guess {np.concatenate(ident).mean():.1f})",
    flush=True,
  )


def main():
  ap = argparse.ArgumentParser()
  ap.add_argument("root")
  ap.add_argument("--steps", type=int, default=3000)
  ap.add_argument("--batch", type=int, default=64)
  args = ap.parse_args()
  t0 = time.time()
  Xtr, AZtr, ELtr, Rtr, _ = load(args.root, "train", 4)
  Xva, AZva, ELva, Rva, Ova = load(args.root, "val", 8)
  atr, etr = bins(AZtr, ELtr)
  ava, eva = bins(AZva, ELva)
  print(f"train {len(Xtr)} frames, val {len(Xva)} frames, loaded in {time.time() - t0:.0f} s")
  ps = init(jax.random.PRNGKey(0))
  sched = optax.cosine_decay_schedule(1e-3, args.steps)
  opt = optax.adam(sched)
  st = opt.init(ps)

  @jax.jit
  def step(ps, st, x, a, e):
    lo, g = jax.value_and_grad(loss_fn)(ps, x, a, e)
    up, st = opt.update(g, st, ps)
    return optax.apply_updates(ps, up), st, lo

  pred = jax.jit(forward)
  rng = np.random.default_rng(0)
  for i in range(args.steps + 1):
    idx = rng.integers(0, len(Xtr), args.batch)
    ps, st, lo = step(ps, st, Xtr[idx], atr[idx], etr[idx])
    if i % 500 == 0:
      lv = np.concatenate([np.asarray(pred(ps, Xva[j : j + 256])) for j in range(0, len(Xva), 256)])
      pa, pe = lv[:, :AZ_BINS].argmax(1), lv[:, AZ_BINS:].argmax(1)
      print(
        f"step {i} loss {float(lo):.3f} val az-bin acc {(pa == ava).mean():.3f}"
        f" el-bin acc {(pe == eva).mean():.3f}  ({time.time() - t0:.0f} s)",
        flush=True,
      )
  report("CNN", rot_from_bins(pa, pe), Rva, Ova)
  ma, me = np.bincount(atr).argmax(), np.bincount(etr).argmax()
  report(
    "most frequent bins", rot_from_bins(np.full_like(ava, ma), np.full_like(eva, me)), Rva, Ova
  )
  report("GT bins (quantisation floor)", rot_from_bins(ava, eva), Rva, Ova)


if __name__ == "__main__":
  main()
