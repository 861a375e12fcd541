"""Build-once loading of the project's native CPU kernels (XLA FFI handlers written in C++).

`load_library(stem, sources)` compiles `sources` with the system C++ compiler into one shared
library, cached per (source hash, flags, jax version, CPU flags) under $ARTSPLAT_CACHE_DIR
(default ~/.cache/artsplat_jax), loads it with ctypes and returns it; any failure raises, and
the callers (splat/native, model/native) fall back to their XLA twins. ARTSPLAT_CXXFLAGS adds
compiler flags; CXX picks the compiler.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Sequence

import jax

FLAGS = [
  "-O3",
  "-march=native",
  "-std=c++17",
  "-shared",
  "-fPIC",
  "-pthread",
  # No errno / FP-trap semantics: lets GCC if-convert and vectorise the fixed-width lane
  # loops. Neither changes any IEEE result (unlike -ffast-math).
  "-fno-math-errno",
  "-fno-trapping-math",
]
if platform.machine().lower() in ("x86_64", "amd64"):
  # GCC tunes some CPUs (e.g. the znver1 it detects on AMD VMs) for 128-bit vectors; ask for
  # the widest the CPU has (AVX2: 8 floats per register; AVX-512: 16).
  FLAGS.append("-mprefer-vector-width=512")
# If -march=native is refused (old compiler, unusual CPU), retry with the portable ones.
FALLBACK_FLAGS = [f for f in FLAGS if not f.startswith(("-march=", "-mprefer-vector-width="))]


def _cpu_flags() -> str:
  try:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
      if line.startswith("flags"):
        return line
  except OSError:
    pass
  return platform.processor()


def _extra_flags() -> list[str]:
  return os.environ.get("ARTSPLAT_CXXFLAGS", "").split()


def library_path(stem: str, sources: Sequence[Path]) -> Path:
  """Where the library built from `sources` with the current flags is cached."""
  key = hashlib.sha256()
  for src in sources:
    key.update(Path(src).read_bytes())
  key.update(" ".join(FLAGS + _extra_flags()).encode())
  key.update(jax.__version__.encode())
  key.update(_cpu_flags().encode())
  key.update(platform.machine().encode())
  root = Path(os.environ.get("ARTSPLAT_CACHE_DIR", Path.home() / ".cache" / "artsplat_jax"))
  return root / f"{stem}_{key.hexdigest()[:16]}.so"


def build(out: Path, sources: Sequence[Path]) -> None:
  """Compile `sources` into the shared library `out` (RuntimeError with the compiler's
  message if both the native and the portable flags fail)."""
  cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
  if cxx is None:
    raise RuntimeError("no C++ compiler (g++/c++) on PATH")
  out.parent.mkdir(parents=True, exist_ok=True)
  # Build into a temporary file and rename: concurrent processes never load a partial file.
  fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
  os.close(fd)
  srcs = [str(s) for s in sources]
  errors = []
  for flags in (FLAGS, FALLBACK_FLAGS):
    cmd = [cxx, *flags, *_extra_flags(), f"-I{jax.ffi.include_dir()}", *srcs, "-o", tmp]
    try:
      subprocess.run(cmd, check=True, capture_output=True, text=True)
      os.replace(tmp, out)
      return
    except (subprocess.CalledProcessError, OSError) as e:
      errors.append(getattr(e, "stderr", None) or str(e))
  os.unlink(tmp)
  raise RuntimeError(f"building the native kernels failed:\n{errors[-1][-2000:]}")


def load_library(stem: str, sources: Sequence[Path], symbols: Sequence[str]) -> ctypes.CDLL:
  """Build `sources` (once per cache key), load the library and register each FFI handler
  symbol in `symbols` as a CPU custom-call target of the same name."""
  path = library_path(stem, sources)
  if not path.exists():
    build(path, sources)
  lib = ctypes.cdll.LoadLibrary(str(path))
  for symbol in symbols:
    jax.ffi.register_ffi_target(symbol, jax.ffi.pycapsule(getattr(lib, symbol)), platform="cpu")
  return lib
