"""Native CPU path of `render_views` (backend="native"): four XLA FFI kernels, two custom VJPs.

1. `project` (project_cpu.cc): projection + culling + screen boxes + tile rectangles + SH
   colour for every (camera, Gaussian), written as one 12-float instance record, with a
   hand-written VJP. Twin of projection.project_gaussians + sh.sh_to_color + tiles.tile_rects
   (the XLA versions, which stay the reference and the GPU/TPU path).
2. `bin_csr` (raster_cpu.cc): exact per-tile counts and depth-sorted per-tile lists in CSR form
   (no [tile_capacity, tiles] table, no pair buffer sort), truncated at `tile_capacity` per
   tile and `capacity` overall exactly like the XLA binning, so `overflow` means the same.
3. `raster` (raster_cpu.cc): tiled compositing straight into [C, H, W] maps, with a
   recomputing VJP (only the final transmittance and last-blended index are kept).
Nothing between the stages is transposed, gathered or sorted by XLA.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from artsplat_jax.splat import native
from artsplat_jax.splat.tiles import TileGrid

REC = 12  # record columns: mx, my, a, b, c, o, r, g, b, depth, L, ey (last two not differentiable)


class ProjectConfig(NamedTuple):
  """Static projection settings (hashable)."""

  width: int
  height: int
  grid_w: int
  grid_h: int
  degree: int
  near: float
  far: float
  eps2d: float
  antialiased: bool


def _target(kind, dtype):
  return native.TARGETS[(kind, jnp.dtype(dtype).name)]


def _project_attrs(cfg: ProjectConfig):
  return dict(
    width=np.int64(cfg.width),
    height=np.int64(cfg.height),
    grid_w=np.int64(cfg.grid_w),
    grid_h=np.int64(cfg.grid_h),
    degree=np.int64(cfg.degree),
    near=np.float64(cfg.near),
    far=np.float64(cfg.far),
    eps2d=np.float64(cfg.eps2d),
    antialiased=np.int64(bool(cfg.antialiased)),
  )


def _project_fwd_call(means, quats, scales, opacities, sh, viewmats, Ks, cfg):
  c, n, dt = viewmats.shape[0], means.shape[0], means.dtype
  out = (jax.ShapeDtypeStruct((c, n, REC), dt), jax.ShapeDtypeStruct((c, n, 4), jnp.int32))
  return jax.ffi.ffi_call(_target("project_fwd", dt), out, vmap_method="sequential")(
    means, quats, scales, opacities, sh, viewmats, Ks, **_project_attrs(cfg)
  )


@functools.partial(jax.custom_vjp, nondiff_argnums=(7,))
def project(means, quats, scales, opacities, sh, viewmats, Ks, cfg: ProjectConfig):
  """Instance records of every (camera, Gaussian).

  Args:
    means [N, 3], quats [N, 4] (w, x, y, z), scales [N, 3], opacities [N], sh [N, K, 3],
    viewmats [C, 4, 4] world -> camera, Ks [C, 3, 3] (one dtype, float32 or float64).
  Returns:
    rec [C, N, 12]: means2d (px), conic (a, b, c), opacity (x compensation when antialiased),
    colour (SH + 0.5, clamped at 0), camera depth, and two non-differentiable window helpers;
    culled instances have zeros (colour excepted, as in the XLA twin).
    rects [C, N, 4] int32 tile rectangles (x0, x1, y0, y1), half-open, empty when culled.
  """
  return _project_fwd_call(means, quats, scales, opacities, sh, viewmats, Ks, cfg)


def _project_vjp_fwd(means, quats, scales, opacities, sh, viewmats, Ks, cfg):
  out = _project_fwd_call(means, quats, scales, opacities, sh, viewmats, Ks, cfg)
  return out, (means, quats, scales, opacities, sh, viewmats, Ks, out[0])


def _project_vjp_bwd(cfg, res, cts):
  inputs, rec = res[:7], res[7]
  d_rec = cts[0]
  dt = rec.dtype
  out = tuple(jax.ShapeDtypeStruct(x.shape, dt) for x in inputs)
  return jax.ffi.ffi_call(_target("project_bwd", dt), out, vmap_method="sequential")(
    *inputs, rec, jnp.asarray(d_rec, dt), **_project_attrs(cfg)
  )


project.defvjp(_project_vjp_fwd, _project_vjp_bwd)


def _bin_csr(
  rects, rec, n_per_cam: int, num_cameras: int, grid: TileGrid, capacity: int, tile_capacity: int
):
  """Depth-sorted per-tile lists in CSR form (not differentiable).

  Args:
    rects [I, 4] int32 (camera-major instances, I = C * N); rec [I, 12] (depth = column 9).
  Returns:
    lists [capacity] int32 instance ids, offsets [C * tiles + 1] int32 (tile t owns
    lists[offsets[t]:offsets[t + 1]]), counts [C * tiles] int32 exact (untruncated).
  """
  nt = num_cameras * grid.num_tiles
  out = (
    jax.ShapeDtypeStruct((capacity,), jnp.int32),
    jax.ShapeDtypeStruct((nt + 1,), jnp.int32),
    jax.ShapeDtypeStruct((nt,), jnp.int32),
  )
  return jax.ffi.ffi_call(_target("bin_csr", rec.dtype), out, vmap_method="sequential")(
    rects,
    jax.lax.stop_gradient(rec),
    n_per_cam=np.int64(n_per_cam),
    grid_w=np.int64(grid.grid_w),
    tiles_per_cam=np.int64(grid.num_tiles),
    tile_capacity=np.int64(tile_capacity),
  )


class RasterConfig(NamedTuple):
  """Static compositor settings (hashable)."""

  num_cameras: int
  height: int
  width: int
  max_alpha: float


def _raster_fwd_call(rec, lists, offsets, cfg: RasterConfig):
  dt = rec.dtype
  shape = (cfg.num_cameras, cfg.height, cfg.width)
  out = (
    jax.ShapeDtypeStruct(shape + (4,), dt),
    jax.ShapeDtypeStruct(shape, dt),
    jax.ShapeDtypeStruct(shape, jnp.int32),
  )
  return jax.ffi.ffi_call(_target("raster_fwd", dt), out, vmap_method="sequential")(
    rec, lists, offsets, max_alpha=np.dtype(dt).type(cfg.max_alpha)
  )


@functools.partial(jax.custom_vjp, nondiff_argnums=(3,))
def raster(rec, lists, offsets, cfg: RasterConfig):
  """Composite the per-tile lists.

  Args:
    rec [I, 12] instance records; lists, offsets from `bin_csr`; cfg static.
  Returns:
    acc [C, H, W, 4] (sum of alpha T (r, g, b, depth)), trans [C, H, W] final transmittance.
  """
  acc, trans, _ = _raster_fwd_call(rec, lists, offsets, cfg)
  return acc, trans


def _raster_vjp_fwd(rec, lists, offsets, cfg):
  acc, trans, last = _raster_fwd_call(rec, lists, offsets, cfg)
  return (acc, trans), (rec, lists, offsets, trans, last)


def _raster_vjp_bwd(cfg, res, cts):
  rec, lists, offsets, trans, last = res
  g_acc, g_trans = cts
  dt = rec.dtype
  d_rec = jax.ffi.ffi_call(
    _target("raster_bwd", dt), jax.ShapeDtypeStruct(rec.shape, dt), vmap_method="sequential"
  )(
    rec,
    lists,
    offsets,
    trans,
    last,
    jnp.asarray(g_acc, dt),
    jnp.asarray(g_trans, dt),
    max_alpha=np.dtype(dt).type(cfg.max_alpha),
  )
  return d_rec, None, None


raster.defvjp(_raster_vjp_fwd, _raster_vjp_bwd)


def render_native(
  means,
  quats,
  scales,
  opacities,
  sh,
  viewmats,
  Ks,
  grid: TileGrid,
  *,
  capacity: int,
  tile_capacity: int,
  max_alpha: float,
  near: float,
  far: float,
  eps2d: float,
  antialiased: bool,
  degree: int,
):
  """The whole native pipeline for C cameras.

  Returns acc [C, H, W, 4], trans [C, H, W], counts [C * tiles] (exact per-tile counts).
  """
  c, n = viewmats.shape[0], means.shape[0]
  pcfg = ProjectConfig(
    grid.width,
    grid.height,
    grid.grid_w,
    grid.grid_h,
    int(degree),
    float(near),
    float(far),
    float(eps2d),
    bool(antialiased),
  )
  rec, rects = project(means, quats, scales, opacities, sh, viewmats, Ks, pcfg)
  rec = rec.reshape(c * n, REC)
  rects = rects.reshape(c * n, 4)
  lists, offsets, counts = _bin_csr(rects, rec, n, c, grid, capacity, tile_capacity)
  acc, trans = raster(
    rec, lists, offsets, RasterConfig(c, grid.height, grid.width, float(max_alpha))
  )
  return acc, trans, counts
