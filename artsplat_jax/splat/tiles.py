"""Tile binning with static shapes: exact counts, a static-capacity pair buffer, depth sort.

Pipeline (all shapes static under jit):
1. every (camera, Gaussian) instance covers a rectangle of 16x16-pixel tiles (its opacity-aware
   screen box, half-open [x0, x1) x [y0, y1) in tile units);
2. exact per-tile counts come from a 2D difference array (independent of the buffer size);
3. instances are expanded into `capacity` pair slots by prefix sum: slot s belongs to the
   instance whose cumulative count first exceeds s (no scatter of pairs, no data-dependent shape);
4. one stable `lax.sort` on (global tile id, depth) orders each tile's list front to back, ties
   broken by instance index (the same order as a stable depth sort of the dense twin);
5. the per-tile lists are laid out as a [tile_capacity, num_tiles] table of instance ids,
   padded with a sentinel instance (zero opacity).

Overflow (pairs > capacity, or a tile with more than tile_capacity entries) is reported, never
hidden: the caller re-runs with larger buckets (`render.render_retry`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

TILE = 16  # tile side in pixels (gsplat / INRIA BLOCK_X = BLOCK_Y)


class TileGrid(NamedTuple):
  """Static tile layout of one image."""

  width: int
  height: int
  grid_w: int
  grid_h: int

  @property
  def num_tiles(self) -> int:
    return self.grid_w * self.grid_h


def tile_grid(width: int, height: int) -> TileGrid:
  """Tile grid of a width x height image: ceil(W / 16) x ceil(H / 16) tiles."""
  if width <= 0 or height <= 0:
    raise ValueError(
      f"splat.tiles: image size must be positive, got width={width}, height={height}"
    )
  return TileGrid(width, height, -(-width // TILE), -(-height // TILE))


def tile_rects(means2d: jnp.ndarray, radii: jnp.ndarray, grid: TileGrid) -> jnp.ndarray:
  """Tile rectangle of each screen box.

  Args:
    means2d [..., 2] pixels; radii [..., 2] int32 half-extents (0 = culled).
  Returns:
    [..., 4] int32 (x0, x1, y0, y1), half-open, clamped to the grid; empty when culled.
  """
  m = jax.lax.stop_gradient(means2d)
  r = radii.astype(m.dtype)
  live = jnp.all(radii > 0, axis=-1)
  x0 = jnp.clip(jnp.floor((m[..., 0] - r[..., 0]) / TILE), 0, grid.grid_w)
  x1 = jnp.clip(jnp.ceil((m[..., 0] + r[..., 0]) / TILE), 0, grid.grid_w)
  y0 = jnp.clip(jnp.floor((m[..., 1] - r[..., 1]) / TILE), 0, grid.grid_h)
  y1 = jnp.clip(jnp.ceil((m[..., 1] + r[..., 1]) / TILE), 0, grid.grid_h)
  rect = jnp.stack([x0, x1, y0, y1], -1).astype(jnp.int32)
  return jnp.where(live[..., None], rect, 0)


def tile_counts(rects: jnp.ndarray, grid: TileGrid) -> jnp.ndarray:
  """Exact number of instances per tile, [C, grid_h * grid_w] int32, from rects [C, N, 4].

  Uses a 2D difference array (+1/-1 at the rectangle corners, then 2D prefix sums), so the
  cost is O(N + tiles) and the count does not depend on any buffer capacity.
  """
  c, n = rects.shape[:2]
  x0, x1, y0, y1 = (rects[..., i] for i in range(4))
  nonempty = (x1 > x0) & (y1 > y0)
  one = nonempty.astype(jnp.int32)
  cam = jnp.broadcast_to(jnp.arange(c)[:, None], (c, n))
  diff = jnp.zeros((c, grid.grid_h + 1, grid.grid_w + 1), jnp.int32)
  diff = diff.at[cam, y0, x0].add(one)
  diff = diff.at[cam, y0, x1].add(-one)
  diff = diff.at[cam, y1, x0].add(-one)
  diff = diff.at[cam, y1, x1].add(one)
  counts = jnp.cumsum(jnp.cumsum(diff, axis=1), axis=2)[:, : grid.grid_h, : grid.grid_w]
  return counts.reshape(c, grid.num_tiles)


class Binning(NamedTuple):
  """Result of binning C cameras' instances into tiles.

  Instances are flattened camera-major: instance i = c * N + g. Index C * N is the sentinel.
  """

  table: jnp.ndarray  # [tile_capacity, C * num_tiles] int32 instance ids, front to back
  counts: jnp.ndarray  # [C * num_tiles] int32 exact entries per tile
  n_pairs: jnp.ndarray  # [] int32 exact total (tile, instance) pairs
  overflow: jnp.ndarray  # [] bool: n_pairs > capacity or max(counts) > tile_capacity


def bin_instances(
  rects: jnp.ndarray, depths: jnp.ndarray, grid: TileGrid, capacity: int, tile_capacity: int
) -> Binning:
  """Bin instances into depth-sorted per-tile lists with static buffer sizes.

  Args:
    rects [C, N, 4] int32 from `tile_rects`; depths [C, N] camera z (sort key).
    capacity: static number of pair slots; tile_capacity: static per-tile list length.
  The XLA kernel (prefix sum + one `lax.sort` of the pair buffer). The native CPU binning
  (CSR lists, same truncation and `overflow`) is internal to the "native" backend
  (splat/cpu.py), reached through `render_views(..., backend="native")`.
  """
  c, n = rects.shape[:2]
  nt = grid.num_tiles
  sentinel = c * n
  counts = tile_counts(rects, grid).reshape(-1)
  rects = rects.reshape(c * n, 4)
  depths = jax.lax.stop_gradient(depths).reshape(c * n)
  x0, x1, y0, y1 = (rects[:, i] for i in range(4))
  w = jnp.maximum(x1 - x0, 0)
  per = w * jnp.maximum(y1 - y0, 0)  # [CN] tiles per instance
  ends = jnp.cumsum(per)  # inclusive prefix sum
  n_pairs = ends[-1] if c * n > 0 else jnp.zeros((), jnp.int32)
  starts = ends - per

  # Slot s belongs to instance #{i : ends[i] <= s}; computed with a scatter + cumsum over the
  # slots instead of a binary search per slot.
  marks = jnp.zeros((capacity + 1,), jnp.int32).at[ends].add(1, mode="drop")
  inst = jnp.cumsum(marks)[:capacity]  # [capacity]
  slot = jnp.arange(capacity, dtype=jnp.int32)
  live = slot < n_pairs
  inst_c = jnp.minimum(inst, max(c * n - 1, 0))
  if c * n > 0:
    local = slot - starts[inst_c]
    wi = jnp.maximum(w[inst_c], 1)
    tx = x0[inst_c] + local % wi
    ty = y0[inst_c] + local // wi
    cam = inst_c // max(n, 1)
    tile = cam * nt + ty * grid.grid_w + tx
    key_depth = depths[inst_c]
  else:
    tile = jnp.zeros((capacity,), jnp.int32)
    key_depth = jnp.zeros((capacity,), depths.dtype)
  tile = jnp.where(live, tile, c * nt)  # dead slots sort last
  key_depth = jnp.where(live, key_depth, jnp.inf)
  inst = jnp.where(live, inst_c, sentinel)
  _, _, inst_sorted = jax.lax.sort((tile, key_depth, inst), num_keys=2, is_stable=True)

  tile_start = jnp.cumsum(counts) - counts  # [C * nt] exclusive prefix sum
  k = jnp.arange(tile_capacity, dtype=jnp.int32)[:, None]
  pos = tile_start[None, :] + k
  ok = (k < counts[None, :]) & (pos < capacity)
  table = jnp.where(ok, inst_sorted[jnp.clip(pos, 0, max(capacity - 1, 0))], sentinel)
  max_count = jnp.max(counts) if counts.size else jnp.zeros((), jnp.int32)
  overflow = (n_pairs > capacity) | (max_count > tile_capacity)
  return Binning(table=table.astype(jnp.int32), counts=counts, n_pairs=n_pairs, overflow=overflow)
