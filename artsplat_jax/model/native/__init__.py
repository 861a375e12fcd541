"""Native CPU attention forward (`attention_cpu.cc`, an XLA FFI handler), built with the system
C++ compiler on first use by `artsplat_jax.native_build`.

`available()` is False (with a warning, once) when no compiler is found or the build fails;
model/attention.py then uses its XLA blockwise version. ARTSPLAT_NATIVE=0 forces that fallback
(it also turns off the rasterizer's native kernels).
"""

from __future__ import annotations

import functools
import math
import os
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from artsplat_jax import native_build

_SRCS = (Path(__file__).with_name("attention_cpu.cc"),)
TARGET = "ArtsplatAttnFwdF32"


@functools.lru_cache(maxsize=None)
def available() -> bool:
  """Build (once), load and register the handler; False (with a warning) if that fails."""
  if os.environ.get("ARTSPLAT_NATIVE", "1") == "0":
    return False
  try:
    native_build.load_library("artsplat_attention_cpu", _SRCS, (TARGET,))
    return True
  except Exception as e:  # noqa: BLE001 - any failure means: use the XLA blockwise version
    warnings.warn(
      f"artsplat_jax.model: native CPU attention unavailable ({e}); using the XLA version",
      RuntimeWarning,
      stacklevel=2,
    )
    return False


def attention_fwd(qg, kg, vg):
  """Softmax attention of groups, fp32: qg [G, Tq, d], kg [G, Tk, d], vg [G, Tk, dv] ->
  (o [G, Tq, dv], scaled row max ms [G, Tq] = max_j(q·k_j)/√d, row sum l [G, Tq] =
  Σ_j exp(q·k_j/√d − ms)), the statistics model/attention.py's blockwise backward takes.
  Needs `available()`; no mask (the caller falls back to XLA for masked attention)."""
  G, tq, d = qg.shape
  out = (
    jax.ShapeDtypeStruct((G, tq, vg.shape[-1]), jnp.float32),
    jax.ShapeDtypeStruct((G, tq), jnp.float32),
    jax.ShapeDtypeStruct((G, tq), jnp.float32),
  )
  f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
  return jax.ffi.ffi_call(TARGET, out, vmap_method="sequential")(
    f32(qg), f32(kg), f32(vg), scale=np.float32(1.0 / math.sqrt(d))
  )
