"""Public rasterizer API: `render`, `render_views`, `render_retry`, `plan_buckets`, and
`rasterize` (the same for a `geometry.Gaussians` container).

Stages: projection (per camera) -> SH colour -> tile binning into static buffers -> tiled
compositing with a custom VJP. Colour and camera depth are composited together as 4 features
(gsplat "RGB+D"). Everything is jit/vmap/grad-safe; buffer sizes are static arguments.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from artsplat_jax.geometry.gaussians import GAUSSIAN_FIELDS, Gaussians
from artsplat_jax.splat import native
from artsplat_jax.splat.backends import (
  Backend,
  get_backend,
  register_backend,
  resolve_backend,  # noqa: F401 (re-exported)
)
from artsplat_jax.splat.composite import CompositeConfig, composite
from artsplat_jax.splat.projection import EPS2D, project_gaussians, view_directions
from artsplat_jax.splat.sh import sh_degree_from_coeffs, sh_to_color
from artsplat_jax.splat.tiles import TILE, TileGrid, bin_instances, tile_grid, tile_rects

# AnySplat was trained with gsplat 1.4.0, whose alpha clamp is 0.999; matching it keeps rendered
# images of pretrained weights identical to the reference. (INRIA and gsplat >= 2026 use 0.99.)
DEFAULT_MAX_ALPHA = 0.999
_STATIC = (
  "height",
  "width",
  "max_alpha",
  "antialiased",
  "capacity",
  "tile_capacity",
  "near",
  "far",
  "eps2d",
  "sh_degree",
  "chunk",
  "tiles_per_group",
  "backend",
)


@struct.dataclass
class RenderResult:
  """Rendered maps of one camera (leading [C] from `render_views`).

  color [H, W, 3]: composited colour + T_final * background (not clamped to [0, 1]).
  alpha [H, W]: 1 - T_final.  depth [H, W]: sum_i w_i z_i (gsplat "D", camera z).
  expected_depth [H, W]: depth / max(alpha, 1e-10) (gsplat "ED"; 0 where alpha = 0).
  overflow []: True when a static buffer was too small (the image is then incomplete).
  n_pairs []: exact (tile, Gaussian) pairs of this camera; max_tile_count []: its busiest tile.
  """

  color: jnp.ndarray
  alpha: jnp.ndarray
  depth: jnp.ndarray
  expected_depth: jnp.ndarray
  overflow: jnp.ndarray
  n_pairs: jnp.ndarray
  max_tile_count: jnp.ndarray


def bucket(n: int, minimum: int = 256) -> int:
  """Next power of two >= max(n, minimum): the static sizes used so that retries recompile
  only a few times."""
  return 1 << max(int(minimum) - 1, int(n) - 1, 0).bit_length()


def default_buckets(n: int, num_cameras: int, grid: TileGrid) -> tuple[int, int]:
  """Capacity guess when the caller gives none: 4 tiles per Gaussian per camera, and a per-tile
  bound of 4x the mean load. A guess only: overflow is reported, `render_retry` fixes it."""
  capacity = bucket(4 * n * num_cameras, 1024)
  tiles = num_cameras * grid.num_tiles
  tile_capacity = min(capacity, bucket(4 * capacity // tiles, 256))
  return capacity, tile_capacity


def _check_inputs(
  fn, means, quats, scales, opacities, sh, viewmats, Ks, height, width, background, max_alpha
):
  n = means.shape[0] if means.ndim == 2 else -1
  expect = {
    "means": (means, (n, 3)),
    "quats": (quats, (n, 4)),
    "scales": (scales, (n, 3)),
    "opacities": (opacities, (n,)),
  }
  for name, (arr, shape) in expect.items():
    if arr.shape != shape:
      raise ValueError(
        f"splat.{fn}: {name} has shape {arr.shape}, expected {shape} (N = {n} from means [N, 3])"
      )
  if sh.ndim != 3 or sh.shape[0] != n:
    raise ValueError(f"splat.{fn}: sh has shape {sh.shape}, expected [N={n}, K, C]")
  sh_degree_from_coeffs(sh.shape[1])
  if sh.shape[2] != 3:
    raise ValueError(f"splat.{fn}: sh has {sh.shape[2]} channels, expected 3 (RGB)")
  if viewmats.ndim != 3 or viewmats.shape[1:] != (4, 4):
    raise ValueError(
      f"splat.{fn}: viewmat(s) shape {viewmats.shape[1:] if viewmats.ndim == 3 else viewmats.shape} "
      f"is not [4, 4]"
    )
  if Ks.shape != (viewmats.shape[0], 3, 3):
    raise ValueError(
      f"splat.{fn}: K(s) shape {Ks.shape} does not match [{viewmats.shape[0]}, 3, 3]"
    )
  if not (
    isinstance(height, (int, np.integer))
    and isinstance(width, (int, np.integer))
    and height > 0
    and width > 0
  ):
    raise ValueError(
      f"splat.{fn}: height/width must be positive Python ints, got {height!r}, {width!r}"
    )
  if background is not None and jnp.shape(background) != (3,):
    raise ValueError(f"splat.{fn}: background has shape {jnp.shape(background)}, expected [3]")
  if not 0.0 < max_alpha < 1.0:
    raise ValueError(f"splat.{fn}: max_alpha={max_alpha} must be in (0, 1)")


def _project_all(
  means,
  quats,
  scales,
  opacities,
  sh,
  viewmats,
  Ks,
  height,
  width,
  *,
  near,
  far,
  eps2d,
  antialiased,
  sh_degree,
):
  """Projection + SH colour for every camera: `Projected` with leading [C] and colours [C,N,3]."""
  proj = jax.vmap(
    lambda vm, k: project_gaussians(
      means,
      quats,
      scales,
      opacities,
      vm,
      k,
      width,
      height,
      near=near,
      far=far,
      eps2d=eps2d,
      antialiased=antialiased,
    )
  )(viewmats, Ks)
  colors = jax.vmap(lambda vm: sh_to_color(sh, view_directions(means, vm), sh_degree))(viewmats)
  return proj, colors


def _tile_origins(grid: TileGrid, num_cameras: int, dtype):
  t = np.arange(grid.num_tiles)
  ox = np.tile((t % grid.grid_w) * TILE, num_cameras)
  oy = np.tile((t // grid.grid_w) * TILE, num_cameras)
  return jnp.asarray(ox, dtype), jnp.asarray(oy, dtype)


def _lanes_to_image(x: jnp.ndarray, grid: TileGrid, num_cameras: int) -> jnp.ndarray:
  """[..., C * tiles, 256] lanes -> [..., C, H, W] image (edge tiles cropped)."""
  lead = x.shape[:-2]
  x = x.reshape(lead + (num_cameras, grid.grid_h, grid.grid_w, TILE, TILE))
  nd = len(lead)
  perm = tuple(range(nd)) + (nd, nd + 1, nd + 3, nd + 2, nd + 4)
  x = x.transpose(perm).reshape(lead + (num_cameras, grid.grid_h * TILE, grid.grid_w * TILE))
  return x[..., : grid.height, : grid.width]


def _finish(acc_img, trans_img, background, dtype):
  """acc [..., H, W, 4] (rgb, depth), trans [..., H, W] -> colour, alpha, depth, expected depth."""
  bg = jnp.ones((3,), dtype) if background is None else jnp.asarray(background, dtype)
  color = acc_img[..., :3] + trans_img[..., None] * bg
  alpha = 1.0 - trans_img
  depth = acc_img[..., 3]
  return color, alpha, depth, depth / jnp.maximum(alpha, 1e-10)


@functools.partial(jax.jit, static_argnames=_STATIC)
def render_views(
  means,
  quats,
  scales,
  opacities,
  sh,
  viewmats,
  Ks,
  height: int,
  width: int,
  background=None,
  *,
  max_alpha: float = DEFAULT_MAX_ALPHA,
  antialiased: bool = False,
  capacity: int | None = None,
  tile_capacity: int | None = None,
  near: float = 0.01,
  far: float = 1e10,
  eps2d: float = EPS2D,
  sh_degree: int | None = None,
  chunk: int = 32,
  tiles_per_group: int = 64,
  backend: str = "auto",
) -> RenderResult:
  """Render one set of Gaussians from C cameras in one call (one binning, one sort).

  Args:
    means [N, 3] world; quats [N, 4] (w, x, y, z), normalised inside; scales [N, 3] std devs
    (not logs); opacities [N] in [0, 1]; sh [N, K, 3], K = (d + 1)^2, d in 0..4.
    viewmats [C, 4, 4] world -> camera (OpenCV); Ks [C, 3, 3] pixels, pixel centres at +0.5.
    height, width: static image size. background: [3] colour (None = white).
    max_alpha: per-pair alpha clamp (0.999 = gsplat 1.4 / AnySplat default; 0.99 = INRIA).
    antialiased: gsplat's opacity compensation for the eps2d dilation.
    capacity: static number of (tile, Gaussian) pair slots over all C cameras;
    tile_capacity: static per-tile list bound. None = `default_buckets` (a guess).
    near, far: camera-z culling; eps2d: 2D dilation in px^2; sh_degree: evaluate a lower
    degree than stored. chunk, tiles_per_group: XLA compositor scheduling (speed only).
    backend: a name in splat/backends.py's registry: "xla" (lockstep scan, any platform),
    "native" (C++ CPU kernel through the XLA FFI: dynamic per-tile loops, same results) or
    "auto" (native on CPU when it builds, else xla).
  Returns:
    `RenderResult` with leading [C]. `overflow` is True (for every camera) when either buffer
    was too small; `n_pairs` / `max_tile_count` are exact regardless, so the next bucket is known.
  """
  if viewmats.ndim == 2 or Ks.ndim == 2:
    raise ValueError(
      "splat.render_views: viewmats [C, 4, 4] and Ks [C, 3, 3] expected; use "
      "render() for one camera"
    )
  _check_inputs(
    "render_views",
    means,
    quats,
    scales,
    opacities,
    sh,
    viewmats,
    Ks,
    height,
    width,
    background,
    max_alpha,
  )
  dtype = jnp.result_type(means.dtype, jnp.float32)
  means, quats, scales, opacities, sh, viewmats, Ks = (
    jnp.asarray(x, dtype) for x in (means, quats, scales, opacities, sh, viewmats, Ks)
  )
  n, c = means.shape[0], viewmats.shape[0]
  grid = tile_grid(width, height)
  cap0, tcap0 = default_buckets(n, c, grid)
  capacity = cap0 if capacity is None else int(capacity)
  tile_capacity = min(tcap0, capacity) if tile_capacity is None else int(tile_capacity)
  if capacity < 1 or tile_capacity < 1:
    raise ValueError(
      f"splat.render_views: capacity={capacity} and tile_capacity={tile_capacity} must be >= 1"
    )

  render_fn = get_backend(backend).render
  acc, trans, counts, overflow = render_fn(
    means,
    quats,
    scales,
    opacities,
    sh,
    viewmats,
    Ks,
    grid,
    capacity=capacity,
    tile_capacity=tile_capacity,
    max_alpha=max_alpha,
    near=near,
    far=far,
    eps2d=eps2d,
    antialiased=antialiased,
    sh_degree=sh_degree,
    chunk=chunk,
    tiles_per_group=tiles_per_group,
  )
  color, alpha, depth, exp_depth = _finish(acc, trans, background, dtype)
  counts = counts.reshape(c, grid.num_tiles)
  return RenderResult(
    color=color,
    alpha=alpha,
    depth=depth,
    expected_depth=exp_depth,
    overflow=jnp.broadcast_to(overflow, (c,)),
    n_pairs=jnp.sum(counts, axis=1),
    max_tile_count=jnp.max(counts, axis=1),
  )


# ------------------------------------------------------------------ the built-in backends
def _render_native(
  means,
  quats,
  scales,
  opacities,
  sh,
  viewmats,
  Ks,
  grid,
  *,
  capacity,
  tile_capacity,
  max_alpha,
  near,
  far,
  eps2d,
  antialiased,
  sh_degree,
  chunk,
  tiles_per_group,
):
  """C++ kernels for every stage (splat/cpu.py); same lists, pixels and gradients as "xla".
  chunk / tiles_per_group (XLA scheduling) do not apply."""
  del chunk, tiles_per_group
  from artsplat_jax.splat import cpu

  stored = sh_degree_from_coeffs(sh.shape[1])
  degree = stored if sh_degree is None else int(sh_degree)
  if degree > stored:
    raise ValueError(f"splat.render_views: sh_degree={degree} > stored degree {stored}")
  acc, trans, counts = cpu.render_native(
    means,
    quats,
    scales,
    opacities,
    sh,
    viewmats,
    Ks,
    grid,
    capacity=capacity,
    tile_capacity=tile_capacity,
    max_alpha=max_alpha,
    near=near,
    far=far,
    eps2d=eps2d,
    antialiased=antialiased,
    degree=degree,
  )
  overflow = (jnp.sum(counts) > capacity) | (jnp.max(counts, initial=0) > tile_capacity)
  return acc, trans, counts, overflow


def _render_xla(
  means,
  quats,
  scales,
  opacities,
  sh,
  viewmats,
  Ks,
  grid,
  *,
  capacity,
  tile_capacity,
  max_alpha,
  near,
  far,
  eps2d,
  antialiased,
  sh_degree,
  chunk,
  tiles_per_group,
):
  """Projection + SH, `bin_instances` (prefix sum + one sort) and the lockstep compositor."""
  dtype = means.dtype
  c, n = viewmats.shape[0], means.shape[0]
  proj, colors = _project_all(
    means,
    quats,
    scales,
    opacities,
    sh,
    viewmats,
    Ks,
    grid.height,
    grid.width,
    near=near,
    far=far,
    eps2d=eps2d,
    antialiased=antialiased,
    sh_degree=sh_degree,
  )
  rects = tile_rects(proj.means2d, proj.radii, grid)  # [C, N, 4]
  binning = bin_instances(rects, proj.depths, grid, capacity, tile_capacity)

  # Instance rows (camera-major) plus one zero sentinel column for padding slots.
  rows = jnp.concatenate(
    [
      proj.means2d,
      proj.conics,
      proj.opacities[..., None],
      colors,
      proj.depths[..., None],
    ],
    axis=-1,
  )
  rows = rows.reshape(c * n, rows.shape[-1])
  feats = jnp.concatenate([rows, jnp.zeros((1, rows.shape[1]), dtype)], 0).T  # [10, CN+1]
  ox, oy = _tile_origins(grid, c, dtype)
  cfg = CompositeConfig(
    max_alpha=float(max_alpha), chunk=int(chunk), tiles_per_group=int(tiles_per_group)
  )
  acc, trans = composite(feats, binning.table, binning.counts, ox, oy, cfg)
  acc_img = _lanes_to_image(acc, grid, c)  # [4, C, H, W]
  trans_img = _lanes_to_image(trans, grid, c)  # [C, H, W]
  return jnp.moveaxis(acc_img, 0, -1), trans_img, binning.counts, binning.overflow


register_backend(
  Backend(
    "native",
    _render_native,
    available=native.available,
    auto_platforms=("cpu",),
    priority=10,
    unavailable_hint="the native CPU compositor could not be built (see the warning); use "
    "backend='xla'",
  )
)
register_backend(Backend("xla", _render_xla, auto_platforms=("*",), priority=0))


def render(
  means,
  quats,
  scales,
  opacities,
  sh,
  viewmat,
  K,
  height: int,
  width: int,
  background=None,
  **kwargs,
) -> RenderResult:
  """Render one camera: `render_views` with C = 1 (same arguments, viewmat [4, 4], K [3, 3]).

  Returns a `RenderResult` with color [H, W, 3], alpha / depth / expected_depth [H, W] and
  scalar overflow / n_pairs / max_tile_count.
  """
  viewmat, K = jnp.asarray(viewmat), jnp.asarray(K)
  if viewmat.shape != (4, 4) or K.shape != (3, 3):
    raise ValueError(
      f"splat.render: viewmat {viewmat.shape} / K {K.shape}; expected "
      f"[4, 4] / [3, 3] (use render_views for many cameras)"
    )
  out = render_views(
    means, quats, scales, opacities, sh, viewmat[None], K[None], height, width, background, **kwargs
  )
  return jax.tree_util.tree_map(lambda x: x[0], out)


def plan_buckets(n_pairs, max_tile_count, headroom: float = 1.0) -> tuple[int, int]:
  """Host-side bucket policy: powers of two covering the measured (exact) needs.

  Args:
    n_pairs: total pairs of the call (sum over cameras); max_tile_count: busiest tile.
    headroom: multiply the needs first (e.g. 1.25 in training so small changes between
    steps do not force a recompile).
  """
  cap = bucket(math.ceil(float(np.sum(n_pairs)) * headroom), 1024)
  tcap = min(cap, bucket(math.ceil(float(np.max(max_tile_count)) * headroom), 256))
  return cap, tcap


def render_retry(
  means,
  quats,
  scales,
  opacities,
  sh,
  viewmat,
  K,
  height: int,
  width: int,
  background=None,
  *,
  capacity: int | None = None,
  tile_capacity: int | None = None,
  max_tries: int = 3,
  **kwargs,
) -> RenderResult:
  """Host-side helper (not jit-able): render, and on overflow re-run with the buckets that the
  exact counts of the overflowed call ask for. Accepts one camera (viewmat [4, 4]) or many
  ([C, 4, 4], via `render_views`). Raises RuntimeError if `max_tries` runs still overflow.
  """
  many = jnp.ndim(viewmat) == 3
  fn = render_views if many else render
  for _ in range(max_tries):
    out = fn(
      means,
      quats,
      scales,
      opacities,
      sh,
      viewmat,
      K,
      height,
      width,
      background,
      capacity=capacity,
      tile_capacity=tile_capacity,
      **kwargs,
    )
    if not bool(np.any(np.asarray(out.overflow))):
      return out
    capacity, tile_capacity = plan_buckets(np.asarray(out.n_pairs), np.asarray(out.max_tile_count))
  raise RuntimeError(
    f"splat.render_retry: still overflowing after {max_tries} tries "
    f"(capacity={capacity}, tile_capacity={tile_capacity})"
  )


def rasterize(
  gaussians: Gaussians,
  viewmats,
  Ks,
  height: int,
  width: int,
  background=None,
  *,
  retry: bool = False,
  **kwargs,
) -> RenderResult:
  """Render a `geometry.Gaussians` container (leading [N]; `part` is ignored) from C cameras.

  The container entry point of `render_views` (viewmats [C, 4, 4], Ks [C, 3, 3]; same keyword
  arguments, same result with leading [C]). retry=True goes through `render_retry` instead
  (host side, not jit-able: re-runs with larger buckets on overflow).
  """
  if not isinstance(gaussians, Gaussians):
    raise TypeError(
      f"splat.rasterize: expected geometry.Gaussians, got {type(gaussians).__name__} "
      "(a dict converts with Gaussians.from_dict)"
    )
  args = [getattr(gaussians, k) for k in GAUSSIAN_FIELDS]
  fn = render_retry if retry else render_views
  return fn(*args, viewmats, Ks, height, width, background, **kwargs)
