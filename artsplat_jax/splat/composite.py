"""Tiled alpha compositing (XLA "lockstep slot scan") with a recomputing custom VJP.

Layout: every tile of every camera is one row of `P = 256` pixel lanes. The compositor scans
over the slot index k of the per-tile lists: step k composites entry k of *every* tile against
its 256 pixels (one fused elementwise loop over tiles x 256 lanes). Slots are grouped in chunks
gated by `lax.cond`, so chunks past the busiest tile or where every pixel has terminated cost
nothing; tiles are processed in groups so that the gate is local.

Per-pixel semantics (gsplat "classic"): sigma = 1/2 (a dx^2 + c dy^2) + b dx dy, skip if
sigma < 0; alpha = min(max_alpha, o exp(-sigma)), skip if alpha < 1/255; if T (1 - alpha) would
be <= 1e-4 the pixel is done and this entry is not blended (exclusive); else accumulate
alpha T f and T <- T (1 - alpha).

The forward pass keeps only the final transmittance and the index of the last blended entry per
pixel. The backward pass walks the lists in reverse, recovers each entry's transmittance by
division (T_i = T_{i+1} / (1 - alpha_i)), and reduces 6 + F partial derivatives per (tile, slot)
which are scatter-added into the instances: no per-pair residuals are stored.

Feature layout `feats [6 + F, I + 1]`: rows (mx, my, a, b, c, o, f_1..f_F) per instance, the
last column a sentinel with o = 0 used for padding slots. Means in pixels, conic (a, b, c) the
inverse 2D covariance, o the compositing opacity, f the composited features (colour, depth).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from artsplat_jax.splat.projection import ALPHA_THRESHOLD
from artsplat_jax.splat.tiles import TILE

TRANSMITTANCE_THRESHOLD = 1e-4
PIXELS = TILE * TILE
NUM_GEOM = 6  # mx, my, a, b, c, o


class CompositeConfig(NamedTuple):
  """Static compositor settings (hashable; used as a nondiff argument)."""

  max_alpha: float
  chunk: int  # slots per gated chunk
  tiles_per_group: int  # tiles composited in lockstep under one gate


def _lane_offsets(dtype):
  lane = jnp.arange(PIXELS)
  return (lane % TILE).astype(dtype) + 0.5, (lane // TILE).astype(dtype) + 0.5


def _pair_terms(g, ox, oy, lx, ly, max_alpha):
  """Per (tile, pixel) quantities of one slot: g [6+F, T]; returns dx, dy, sigma, G, alpha, ok."""
  dx = (g[0] - ox)[:, None] - lx[None, :]  # [T, P] mean - pixel centre
  dy = (g[1] - oy)[:, None] - ly[None, :]
  a, b, c, o = g[2][:, None], g[3][:, None], g[4][:, None], g[5][:, None]
  sigma = 0.5 * (a * dx * dx + c * dy * dy) + b * dx * dy
  gauss = jnp.exp(-jnp.maximum(sigma, 0.0))
  raw = o * gauss
  alpha = jnp.minimum(max_alpha, raw)
  ok = (sigma >= 0.0) & (alpha >= ALPHA_THRESHOLD)
  return dx, dy, sigma, gauss, raw, alpha, ok


def _group_layout(table, counts, ox, oy, tiles_per_group, chunk, sentinel):
  """Pad tiles to whole groups and slots to whole chunks; return [G, kc, chunk, tg] tables."""
  kmax, nt = table.shape
  tg = min(tiles_per_group, nt)
  ng = -(-nt // tg)
  pad_t = ng * tg - nt
  kc = -(-kmax // chunk)
  pad_k = kc * chunk - kmax
  table = jnp.pad(table, ((0, pad_k), (0, pad_t)), constant_values=sentinel)
  counts = jnp.pad(counts, (0, pad_t))
  ox = jnp.pad(ox, (0, pad_t))
  oy = jnp.pad(oy, (0, pad_t))
  table = table.reshape(kc, chunk, ng, tg).transpose(2, 0, 1, 3)
  return table, counts.reshape(ng, tg), ox.reshape(ng, tg), oy.reshape(ng, tg), (ng, tg, nt)


def _forward_impl(feats, table, counts, ox, oy, cfg: CompositeConfig):
  """Returns acc [F, nt, P], t_final [nt, P], last [nt, P] int32 (-1: nothing blended)."""
  nf = feats.shape[0] - NUM_GEOM
  dtype = feats.dtype
  lx, ly = _lane_offsets(dtype)
  tables, counts_g, ox_g, oy_g, (ng, tg, nt) = _group_layout(
    table, counts, ox, oy, cfg.tiles_per_group, cfg.chunk, feats.shape[1] - 1
  )
  kc = tables.shape[1]

  def group_fn(args):
    tab, cnt, gx, gy = args  # [kc, chunk, tg], [tg] x3
    max_cnt = jnp.max(cnt)

    def step(carry, xs):
      trans, acc, done, last = carry
      idx, k = xs
      g = feats[:, idx]  # [6+F, tg]
      _, _, _, _, _, alpha, ok = _pair_terms(g, gx, gy, lx, ly, cfg.max_alpha)
      ok = ok & ~done
      t_next = trans * (1.0 - alpha)
      stop = ok & (t_next <= TRANSMITTANCE_THRESHOLD)
      blend = ok & ~stop
      w = jnp.where(blend, alpha * trans, 0.0)
      acc = acc + w[None] * g[NUM_GEOM:, :, None]
      trans = jnp.where(blend, t_next, trans)
      return (trans, acc, done | stop, jnp.where(blend, k, last)), None

    def chunk_fn(carry, xs):
      tab_c, k0 = xs
      live = (k0 < max_cnt) & ~jnp.all(carry[2])
      ks = k0 + jnp.arange(cfg.chunk, dtype=jnp.int32)
      run = lambda c: jax.lax.scan(step, c, (tab_c, ks))[0]
      return jax.lax.cond(live, run, lambda c: c, carry), None

    init = (
      jnp.ones((tg, PIXELS), dtype),
      jnp.zeros((nf, tg, PIXELS), dtype),
      jnp.zeros((tg, PIXELS), bool),
      jnp.full((tg, PIXELS), -1, jnp.int32),
    )
    k0s = jnp.arange(kc, dtype=jnp.int32) * cfg.chunk
    (trans, acc, _, last), _ = jax.lax.scan(chunk_fn, init, (tab, k0s))
    return acc, trans, last

  acc, trans, last = jax.lax.map(group_fn, (tables, counts_g, ox_g, oy_g))
  acc = acc.transpose(1, 0, 2, 3).reshape(nf, ng * tg, PIXELS)[:, :nt]
  return acc, trans.reshape(ng * tg, PIXELS)[:nt], last.reshape(ng * tg, PIXELS)[:nt]


def _backward_impl(
  feats, table, counts, ox, oy, t_final, last, g_acc, g_trans, cfg: CompositeConfig
):
  """Cotangent of feats [6+F, I+1] given cotangents of acc [F, nt, P] and t_final [nt, P]."""
  nf = feats.shape[0] - NUM_GEOM
  dtype = feats.dtype
  lx, ly = _lane_offsets(dtype)
  tables, counts_g, ox_g, oy_g, (ng, tg, nt) = _group_layout(
    table, counts, ox, oy, cfg.tiles_per_group, cfg.chunk, feats.shape[1] - 1
  )
  kc = tables.shape[1]
  pad = ng * tg - nt

  def to_groups(x, fill=0):
    x = jnp.pad(x, [(0, pad)] + [(0, 0)] * (x.ndim - 1), constant_values=fill)
    return x.reshape((ng, tg) + x.shape[1:])

  t_final_g = to_groups(t_final, 1)
  last_g = to_groups(last, -1)
  g_trans_g = to_groups(g_trans)
  g_acc_g = to_groups(jnp.moveaxis(g_acc, 0, 1))  # [ng, tg, F, P]

  def group_fn(grads, args):
    tab, gx, gy, tf, lst, gtr, gac = args
    gac = jnp.moveaxis(gac, 1, 0)  # [F, tg, P]
    max_last = jnp.max(lst)
    # dL/dalpha_i from the final transmittance: T_final = prod (1 - alpha_j).
    t_term = gtr * tf  # [tg, P]

    def step(carry, xs):
      trans, behind = carry  # [tg, P], [F, tg, P]
      idx, k = xs
      g = feats[:, idx]
      dx, dy, _, gauss, raw, alpha, ok = _pair_terms(g, gx, gy, lx, ly, cfg.max_alpha)
      active = ok & (k <= lst)
      ra = 1.0 / (1.0 - alpha)
      t_i = trans * ra
      w = alpha * t_i
      f = g[NUM_GEOM:, :, None]  # [F, tg, 1]
      d_alpha = jnp.sum(gac * (f * t_i[None] - behind * ra[None]), axis=0) - t_term * ra
      # The max_alpha clamp has zero derivative where it is active (as gsplat).
      d_alpha = jnp.where(active & (raw <= cfg.max_alpha), d_alpha, 0.0)
      o = g[5][:, None]
      d_sigma = -o * gauss * d_alpha
      wa = jnp.where(active, w, 0.0)
      d_f = jnp.sum(wa[None] * gac, axis=-1)  # [F, tg]
      d_geom = jnp.stack(
        [
          jnp.sum(d_sigma * (g[2][:, None] * dx + g[3][:, None] * dy), -1),
          jnp.sum(d_sigma * (g[3][:, None] * dx + g[4][:, None] * dy), -1),
          jnp.sum(d_sigma * 0.5 * dx * dx, -1),
          jnp.sum(d_sigma * dx * dy, -1),
          jnp.sum(d_sigma * 0.5 * dy * dy, -1),
          jnp.sum(gauss * d_alpha, -1),
        ]
      )
      behind = behind + wa[None] * f
      trans = jnp.where(active, t_i, trans)
      return (trans, behind), jnp.concatenate([d_geom, d_f], axis=0)

    def chunk_fn(carry, xs):
      state, grads = carry
      tab_c, k0 = xs
      ks = k0 + jnp.arange(cfg.chunk, dtype=jnp.int32)

      def run(op):
        st, gr = op
        st, per_slot = jax.lax.scan(step, st, (tab_c, ks), reverse=True)
        per_slot = jnp.moveaxis(per_slot, 1, 0).reshape(NUM_GEOM + nf, -1)
        return st, gr.at[:, tab_c.reshape(-1)].add(per_slot)

      return jax.lax.cond(k0 <= max_last, run, lambda op: op, (state, grads)), None

    init = (tf, jnp.zeros((nf, tg, PIXELS), dtype))
    k0s = jnp.arange(kc, dtype=jnp.int32) * cfg.chunk
    (_, grads), _ = jax.lax.scan(chunk_fn, (init, grads), (tab, k0s), reverse=True)
    return grads, None

  grads0 = jnp.zeros_like(feats)
  grads, _ = jax.lax.scan(
    group_fn, grads0, (tables, ox_g, oy_g, t_final_g, last_g, g_trans_g, g_acc_g)
  )
  return grads


@functools.partial(jax.custom_vjp, nondiff_argnums=(5,))
def composite(feats, table, counts, ox, oy, cfg: CompositeConfig):
  """Composite per-tile sorted lists.

  Args:
    feats [6 + F, I + 1]: instance rows (see module docstring); last column the sentinel.
    table [kmax, nt] int32: per-tile instance ids front to back (padding = sentinel).
    counts [nt] int32: entries per tile (only used to skip empty chunks).
    ox, oy [nt]: pixel coordinates of each tile's top-left corner.
    cfg: static `CompositeConfig`.
  Returns:
    acc [F, nt, P] (sum of alpha T f), t_final [nt, P] (final transmittance).
  """
  acc, trans, _ = _forward_impl(feats, table, counts, ox, oy, cfg)
  return acc, trans


def _composite_fwd(feats, table, counts, ox, oy, cfg):
  acc, trans, last = _forward_impl(feats, table, counts, ox, oy, cfg)
  return (acc, trans), (feats, table, counts, ox, oy, trans, last)


def _composite_bwd(cfg, res, cts):
  feats, table, counts, ox, oy, trans, last = res
  g_acc, g_trans = cts
  d_feats = _backward_impl(feats, table, counts, ox, oy, trans, last, g_acc, g_trans, cfg)
  return d_feats, None, None, None, None


composite.defvjp(_composite_fwd, _composite_bwd)
