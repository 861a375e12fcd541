"""Differentiable 3D Gaussian rasterizer (gsplat "classic" semantics) in JAX.

Public API:
  render(...) -> RenderResult            one camera, tiled, custom VJP
  render_views(...) -> RenderResult [C]  many cameras of one Gaussian set in one call
  rasterize(gaussians, viewmats, Ks, ...) render_views (or render_retry) of a geometry.Gaussians
  render_dense(...) -> RenderResult      dense reference twin (every Gaussian x every pixel)
  render_retry(...) -> RenderResult      host-side: re-run with larger buckets on overflow
  plan_buckets(n_pairs, max_tile_count)  host-side bucket policy (powers of two)
Backends (`backend=`, registry in splat/backends.py: name -> availability, render function;
a new backend is one `register_backend` call): "xla" (pure-XLA lockstep scan; any platform,
vmap-parallel) and "native" (C++ kernels through the XLA FFI, CPU only, built on first use);
"auto" picks native on CPU when it builds. Both give the same lists, pixels and gradients.
EPS2D (0.3 px^2) is the one default of the 2D dilation.
Building blocks (the XLA kernels; the native ones are internal to splat/cpu.py):
projection.project_gaussians, sh.sh_basis / sh_to_color, tiles.bin_instances, composite.composite.
"""

from artsplat_jax.splat.api import (
  DEFAULT_MAX_ALPHA,
  RenderResult,
  bucket,
  plan_buckets,
  rasterize,
  render,
  render_retry,
  render_views,
)
from artsplat_jax.splat.backends import Backend, backend_names, get_backend, register_backend
from artsplat_jax.splat.dense import render_dense
from artsplat_jax.splat.native import available as native_available
from artsplat_jax.splat.projection import EPS2D
from artsplat_jax.splat.sh import sh_basis, sh_to_color

__all__ = [
  "Backend",
  "DEFAULT_MAX_ALPHA",
  "EPS2D",
  "RenderResult",
  "backend_names",
  "bucket",
  "get_backend",
  "native_available",
  "plan_buckets",
  "rasterize",
  "register_backend",
  "render",
  "render_dense",
  "render_retry",
  "render_views",
  "sh_basis",
  "sh_to_color",
]
