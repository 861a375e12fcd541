"""Native CPU compositor: builds `composite_cpu.cc` once with the system C++ compiler, loads it
and registers its XLA FFI handlers.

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

_SRC = Path(__file__).with_name("composite_cpu.cc")
TARGETS = {
    ("fwd", "float32"): "ArtsplatCompositeFwdF32",
    ("fwd", "float64"): "ArtsplatCompositeFwdF64",
    ("bwd", "float32"): "ArtsplatCompositeBwdF32",
    ("bwd", "float64"): "ArtsplatCompositeBwdF64",
    ("bin", "float32"): "ArtsplatBinF32",
    ("bin", "float64"): "ArtsplatBinF64",
}


def _cpu_flags() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return line
    except OSError:
        pass
    return platform.processor()


_FLAGS = ["-O3", "-march=native", "-std=c++17", "-shared", "-fPIC", "-pthread",
          # No errno / FP-trap semantics: lets GCC if-convert and vectorise the 16-lane pixel
          # loops. Neither changes any IEEE result (unlike -ffast-math).
          "-fno-math-errno", "-fno-trapping-math"]
if platform.machine().lower() in ("x86_64", "amd64"):
    _FLAGS.append("-mprefer-vector-width=512")  # one 16-float row per AVX-512 register


def _extra_flags() -> list[str]:
    return os.environ.get("ARTSPLAT_CXXFLAGS", "").split()


def _library_path() -> Path:
    key = hashlib.sha256()
    key.update(_SRC.read_bytes())
    key.update(" ".join(_FLAGS + _extra_flags()).encode())
    key.update(jax.__version__.encode())
    key.update(_cpu_flags().encode())
    key.update(platform.machine().encode())
    root = Path(os.environ.get("ARTSPLAT_CACHE_DIR", Path.home() / ".cache" / "artsplat_jax"))
    return root / f"composite_cpu_{key.hexdigest()[:16]}.so"


def _build(out: Path) -> None:
    cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        raise RuntimeError("no C++ compiler (g++/c++) on PATH")
    out.parent.mkdir(parents=True, exist_ok=True)
    # Build into a temporary file and rename: concurrent processes never load a partial file.
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    cmd = [cxx, *_FLAGS, *_extra_flags(), f"-I{jax.ffi.include_dir()}", str(_SRC), "-o", tmp]
    try:
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        os.replace(tmp, out)
    except subprocess.CalledProcessError as e:
        os.unlink(tmp)
        raise RuntimeError(f"building {_SRC.name} failed:\n{e.stderr[-2000:]}") from e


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
            jax.ffi.register_ffi_target(symbol, jax.ffi.pycapsule(getattr(lib, symbol)),
                                        platform="cpu")
        return True
    except Exception as e:  # noqa: BLE001 - any failure means: use the XLA compositor
        warnings.warn(f"artsplat_jax.splat: native CPU compositor unavailable ({e}); "
                      f"using the XLA compositor", RuntimeWarning, stacklevel=2)
        return False
