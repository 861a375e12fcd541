"""Rasterizer backends: a registry of name -> (availability, render function).

`render_views(..., backend=name)` looks the name up here; "auto" picks, in registration order
of `priority` (highest first), the first backend that lists the current JAX platform in
`auto_platforms` and is available. Built in (registered by splat/api.py): "native" (C++ CPU
kernels through the XLA FFI, splat/cpu.py; priority 10 on "cpu") and "xla" (pure-XLA lockstep
scan, any platform; priority 0, the fallback).

Adding a backend is one `register_backend(Backend(...))` call with a render function of this
contract (all arrays in one float dtype; the sizes are static):

  render(means [N, 3], quats [N, 4] wxyz, scales [N, 3], opacities [N], sh [N, K, 3],
         viewmats [C, 4, 4] world->camera, Ks [C, 3, 3], grid: tiles.TileGrid, *, capacity,
         tile_capacity, max_alpha, near, far, eps2d, antialiased, sh_degree (None = stored),
         chunk, tiles_per_group) -> (acc [C, H, W, 4] (rgb, camera-z depth, premultiplied by
         the blend weights), trans [C, H, W] final transmittance, counts [C * tiles] int32
         exact (untruncated) pairs per tile, overflow [] bool)

with gsplat "classic" per-pair semantics (tests/test_splat_render.py checks every registered
backend against the dense twin, values and gradients). `render_views` turns that into a
`RenderResult` (background, alpha, expected depth, pair counts).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Dict, Tuple

import jax


@dataclasses.dataclass(frozen=True)
class Backend:
  """One rasterizer implementation.

  name: the `backend=` string. render: the function above. available: () -> bool, may build
  or load things on first call (cache it). auto_platforms: JAX platforms ("cpu", "gpu",
  "tpu"; "*" = any) on which "auto" may pick it; priority: higher wins under "auto".
  unavailable_hint: appended to the error when it is requested but not available.
  """

  name: str
  render: Callable
  available: Callable[[], bool] = lambda: True
  auto_platforms: Tuple[str, ...] = ()
  priority: int = 0
  unavailable_hint: str = ""


_REGISTRY: Dict[str, Backend] = {}


def register_backend(backend: Backend) -> Backend:
  """Add (or replace) a backend under `backend.name` ("auto" is reserved)."""
  if backend.name == "auto":
    raise ValueError("splat.register_backend: the name 'auto' is reserved")
  _REGISTRY[backend.name] = backend
  return backend


def backend_names() -> Tuple[str, ...]:
  """Names accepted by `render_views(backend=...)`: "auto" and every registered backend."""
  return ("auto",) + tuple(_REGISTRY)


def get_backend(name: str) -> Backend:
  """The backend a `backend=` name means ("auto" resolved); ValueError if unknown or
  unavailable (saying which exist / why)."""
  if name == "auto":
    platform = jax.default_backend()
    for b in sorted(_REGISTRY.values(), key=lambda b: -b.priority):
      if (platform in b.auto_platforms or "*" in b.auto_platforms) and b.available():
        return b
    raise ValueError(
      f"splat: backend='auto' found no available backend for platform "
      f"{platform!r} among {tuple(_REGISTRY)}"
    )
  if name not in _REGISTRY:
    raise ValueError(f"splat: backend={name!r}; expected one of {backend_names()}")
  b = _REGISTRY[name]
  if not b.available():
    raise ValueError(
      f"splat: backend={name!r} requested but it is not available here"
      f"{'; ' + b.unavailable_hint if b.unavailable_hint else ''}"
    )
  return b


def resolve_backend(name: str) -> str:
  """The name of the backend `name` means: "auto" -> "native" on CPU when it builds, else
  "xla" (with the built-in registry)."""
  return get_backend(name).name
