"""Native CPU kernels of `render_views(backend="native")` (driven by splat/cpu.py): builds
`project_cpu.cc` and `raster_cpu.cc` into one library with the system C++ compiler (once),
loads it and registers its XLA FFI handlers.

The library is cached per (source hash, jaxlib version, CPU flags) under
$ARTSPLAT_CACHE_DIR (default ~/.cache/artsplat_jax). If no compiler is available or the build
fails, `available()` is False and the rasterizer falls back to the pure-XLA compositor; set
ARTSPLAT_NATIVE=0 to force that fallback.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import jax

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


def _cpu_flags() -> str:
  try:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
      if line.startswith("flags"):
        return line
  except OSError:
    pass
  return platform.processor()


_FLAGS = [
  "-O3",
  "-march=native",
  "-std=c++17",
  "-shared",
  "-fPIC",
  "-pthread",
  # No errno / FP-trap semantics: lets GCC if-convert and vectorise the 16-lane pixel
  # loops. Neither changes any IEEE result (unlike -ffast-math).
  "-fno-math-errno",
  "-fno-trapping-math",
]
if platform.machine().lower() in ("x86_64", "amd64"):
  # GCC tunes some CPUs (e.g. the znver1 it detects on AMD VMs) for 128-bit vectors; ask for
  # the widest the CPU has (AVX2: one 8-pixel half row per register; AVX-512: 16 floats).
  _FLAGS.append("-mprefer-vector-width=512")
# If -march=native is refused (old compiler, unusual CPU), retry with these portable flags.
_FALLBACK_FLAGS = [
  "-O3",
  "-std=c++17",
  "-shared",
  "-fPIC",
  "-pthread",
  "-fno-math-errno",
  "-fno-trapping-math",
]


def _extra_flags() -> list[str]:
  return os.environ.get("ARTSPLAT_CXXFLAGS", "").split()


def _library_path() -> Path:
  key = hashlib.sha256()
  for src in _SRCS:
    key.update(src.read_bytes())
  key.update(" ".join(_FLAGS + _extra_flags()).encode())
  key.update(jax.__version__.encode())
  key.update(_cpu_flags().encode())
  key.update(platform.machine().encode())
  root = Path(os.environ.get("ARTSPLAT_CACHE_DIR", Path.home() / ".cache" / "artsplat_jax"))
  return root / f"artsplat_cpu_{key.hexdigest()[:16]}.so"


def _build(out: Path) -> None:
  cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
  if cxx is None:
    raise RuntimeError("no C++ compiler (g++/c++) on PATH")
  out.parent.mkdir(parents=True, exist_ok=True)
  # Build into a temporary file and rename: concurrent processes never load a partial file.
  fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
  os.close(fd)
  srcs = [str(s) for s in _SRCS]
  errors = []
  for flags in (_FLAGS, _FALLBACK_FLAGS):
    cmd = [cxx, *flags, *_extra_flags(), f"-I{jax.ffi.include_dir()}", *srcs, "-o", tmp]
    try:
      subprocess.run(cmd, check=True, capture_output=True, text=True)
      os.replace(tmp, out)
      return
    except (subprocess.CalledProcessError, OSError) as e:
      errors.append(getattr(e, "stderr", None) or str(e))
  os.unlink(tmp)
  raise RuntimeError(f"building the native kernels failed:\n{errors[-1][-2000:]}")


@functools.lru_cache(maxsize=None)
def available() -> bool:
  """Build (once), load and register the native handlers; False (with a warning) if that fails."""
  if os.environ.get("ARTSPLAT_NATIVE", "1") == "0":
    return False
  try:
    path = _library_path()
    if not path.exists():
      _build(path)
    lib = ctypes.cdll.LoadLibrary(str(path))
    for symbol in TARGETS.values():
      jax.ffi.register_ffi_target(symbol, jax.ffi.pycapsule(getattr(lib, symbol)), platform="cpu")
    return True
  except Exception as e:  # noqa: BLE001 - any failure means: use the XLA compositor
    warnings.warn(
      f"artsplat_jax.splat: native CPU compositor unavailable ({e}); using the XLA compositor",
      RuntimeWarning,
      stacklevel=2,
    )
    return False
