"""Native CPU kernels of `render_views(backend="native")` (driven by splat/cpu.py): builds
`project_cpu.cc` and `raster_cpu.cc` into one library with the system C++ compiler (once),
loads it and registers its XLA FFI handlers.

The library is built and cached by `artsplat_jax.native_build` (per source hash, flags, jax
version and CPU flags, under $ARTSPLAT_CACHE_DIR, default ~/.cache/artsplat_jax). If no compiler is available or the build
fails, `available()` is False and the rasterizer falls back to the pure-XLA compositor; set
ARTSPLAT_NATIVE=0 to force that fallback.
"""

from __future__ import annotations

import functools
import os
import warnings
from pathlib import Path

from artsplat_jax import native_build

_SRCS = tuple(Path(__file__).with_name(f) for f in ("project_cpu.cc", "raster_cpu.cc"))
TARGETS = {
  # Projection + SH, CSR binning, image-layout compositor.
  ("project_fwd", "float32"): "ArtsplatProjectFwdF32",
  ("project_fwd", "float64"): "ArtsplatProjectFwdF64",
  ("project_bwd", "float32"): "ArtsplatProjectBwdF32",
  ("project_bwd", "float64"): "ArtsplatProjectBwdF64",
  ("bin_csr", "float32"): "ArtsplatBinCsrF32",
  ("bin_csr", "float64"): "ArtsplatBinCsrF64",
  ("raster_fwd", "float32"): "ArtsplatRasterFwdF32",
  ("raster_fwd", "float64"): "ArtsplatRasterFwdF64",
  ("raster_bwd", "float32"): "ArtsplatRasterBwdF32",
  ("raster_bwd", "float64"): "ArtsplatRasterBwdF64",
}


@functools.lru_cache(maxsize=None)
def available() -> bool:
  """Build (once), load and register the native handlers; False (with a warning) if that fails."""
  if os.environ.get("ARTSPLAT_NATIVE", "1") == "0":
    return False
  try:
    native_build.load_library("artsplat_cpu", _SRCS, tuple(TARGETS.values()))
    return True
  except Exception as e:  # noqa: BLE001 - any failure means: use the XLA compositor
    warnings.warn(
      f"artsplat_jax.splat: native CPU compositor unavailable ({e}); using the XLA compositor",
      RuntimeWarning,
      stacklevel=2,
    )
    return False
