"""Compiled kernels: find a C compiler, build a kernel's shared library, load it with ctypes.

The numpy code stays the readable reference and the fallback; a kernel (plant/kernel.c,
controllers/kernel.c) is the same arithmetic over the same precomputed data. Two ways a
library is found:

- inside an FMU (bundled): `fmus/build.py` compiled it when the FMU was built and put it next
  to this module together with `native_build.json`, which says what was built (or why
  nothing was). The FMU never compiles at run time; a library for another platform is
  simply not there, and the numpy path is used.
- in the repository (development, tests, the monolithic reference): compiled on first use
  into a cache folder ($SPACEROBOT_CACHE, else $XDG_CACHE_HOME/spacerobot-fmi, else
  ~/.cache/spacerobot-fmi), keyed by a hash of the source, the flags and the compiler, and
  written atomically, so that concurrent processes (sweep workers) can share it.

Without a compiler, or with SPACEROBOT_KERNELS=numpy in the environment, `load` returns None
and callers use numpy. The libraries depend on nothing but the C library and libm.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Dict, Optional, Tuple

import numpy as np

# -O2 without -ffast-math and without fused multiply-add: the kernels follow the numpy
# reference term by term, and the result does not depend on the building machine's FPU.
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-ffp-contract=off", "-fvisibility=hidden")
LIBS = ("-lm",)
BUILD_INFO = "native_build.json"
ENV_SWITCH = "SPACEROBOT_KERNELS"          # "numpy": never load a compiled kernel

_loaded: Dict[str, Tuple[Optional[ctypes.CDLL], str]] = {}


class CompilerError(RuntimeError):
    """No C compiler, or the compiler failed (the message says which and why)."""


def platform_tag() -> str:
    return f"{sys.platform}-{platform.machine().lower()}"


def library_name(stem: str) -> str:
    ext = {"win32": ".dll", "darwin": ".dylib"}.get(sys.platform, ".so")
    return f"{stem}.{platform_tag()}{ext}"


def find_compiler() -> Optional[str]:
    """$CC if set, else the first of cc, gcc, clang on PATH."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None


def compiler_version(cc: str) -> str:
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
        return out.splitlines()[0].strip() if out else cc
    except (OSError, subprocess.SubprocessError):
        return cc


def compile_library(source: Path, out: Path, cc: Optional[str] = None) -> str:
    """Compile `source` into the shared library `out` (atomically); returns the compiler's
    version line. Raises CompilerError naming the problem."""
    cc = cc or find_compiler()
    if cc is None:
        raise CompilerError("no C compiler found (set CC, or install cc/gcc/clang)")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=out.name + ".", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        cmd = [cc, *CFLAGS, "-o", tmp, str(source), *LIBS]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if proc.returncode != 0:
            raise CompilerError(f"{' '.join(cmd)} failed: {proc.stderr.strip()[:2000]}")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return compiler_version(cc)


def cache_dir() -> Path:
    env = os.environ.get("SPACEROBOT_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "spacerobot-fmi"


def local_includes(source: Path) -> list:
    """The files a kernel source includes with #include "...", relative to it (one level:
    our headers include no headers of ours)."""
    found = []
    for line in Path(source).read_text().splitlines():
        line = line.strip()
        if line.startswith("#include") and '"' in line:
            found.append((Path(source).parent / line.split('"')[1]).resolve())
    return found


def _source_key(source: Path, cc: str) -> str:
    h = hashlib.sha256(Path(source).read_bytes())
    for header in local_includes(source):        # a changed header must recompile
        h.update(header.read_bytes())
    h.update(" ".join(CFLAGS + LIBS).encode())
    h.update(compiler_version(cc).encode())
    h.update(platform_tag().encode())
    return h.hexdigest()[:16]


def load(stem: str, source: Path) -> Tuple[Optional[ctypes.CDLL], str]:
    """(library or None, one line saying which path and why) for the kernel `stem` whose C
    source is `source`. Cached per process."""
    if stem in _loaded:
        return _loaded[stem]
    result = _load(stem, Path(source))
    _loaded[stem] = result
    return result


def _load(stem: str, source: Path) -> Tuple[Optional[ctypes.CDLL], str]:
    if os.environ.get(ENV_SWITCH, "").lower() == "numpy":
        return None, f"numpy path ({ENV_SWITCH}=numpy)"
    here = source.parent
    info_path = here / BUILD_INFO
    if info_path.is_file():                                  # bundled inside an FMU
        try:
            info = json.loads(info_path.read_text())
        except (OSError, ValueError) as exc:
            return None, f"numpy path ({info_path.name} unreadable: {exc})"
        lib = here / library_name(stem)
        if not lib.is_file():
            why = info.get("reason") or f"no library for {platform_tag()} in this FMU"
            return None, f"numpy path ({why})"
        try:
            return ctypes.CDLL(str(lib)), f"compiled ({lib.name}, {info.get('compiler', '?')})"
        except OSError as exc:
            return None, f"numpy path ({lib.name} does not load: {exc})"
    cc = find_compiler()                                     # development: compile into the cache
    if cc is None:
        return None, "numpy path (no C compiler found)"
    if not source.is_file():
        return None, f"numpy path ({source} missing)"
    lib = cache_dir() / f"{stem}-{_source_key(source, cc)}" / library_name(stem)
    try:
        if not lib.is_file():
            compile_library(source, lib, cc)
        return ctypes.CDLL(str(lib)), f"compiled ({lib})"
    except (CompilerError, OSError, subprocess.SubprocessError) as exc:
        return None, f"numpy path ({exc})"


def write_build_info(folder: Path, stem: str, compiler: Optional[str], reason: Optional[str]) -> None:
    """The record `load` reads inside an FMU: what was compiled for which platform, or why not."""
    info = {"kernel": stem, "platform": platform_tag(), "library": library_name(stem) if compiler else None,
            "compiler": compiler, "reason": reason, "cflags": list(CFLAGS)}
    (Path(folder) / BUILD_INFO).write_text(json.dumps(info, indent=1) + "\n")


class KernelArrayError(ValueError):
    """An array handed to a compiled kernel that is not what the kernel reads or writes."""


_ndarray = np.ndarray
_DTYPES = {"float64": np.dtype(np.float64), "intc": np.dtype(np.intc)}


def checked(name: str, array, size: int, writable: bool = False, dtype: str = "float64") -> int:
    """The data address of `array` for a C kernel that reads (or, `writable`, writes) `size`
    elements of `dtype` there; KernelArrayError naming the array and both sizes if it is not a
    C-contiguous numpy array of that dtype and size. A kernel never sees a pointer it would read
    or write past (every pointer handed to kernel.c goes through this)."""
    if type(array) is not _ndarray and not isinstance(array, _ndarray):
        raise KernelArrayError(f"kernel array {name}: a {type(array).__name__}, expected a numpy {dtype} array "
                               f"of {size} elements")
    if array.dtype != _DTYPES[dtype]:
        raise KernelArrayError(f"kernel array {name}: dtype {array.dtype}, expected {dtype} ({size} elements)")
    if array.size != size:
        raise KernelArrayError(f"kernel array {name}: {array.size} elements {array.shape}, the kernel "
                               f"{'writes' if writable else 'reads'} {size}")
    if not array.flags.c_contiguous:
        raise KernelArrayError(f"kernel array {name}: not C-contiguous (strides {array.strides})")
    if writable and not array.flags.writeable:
        raise KernelArrayError(f"kernel array {name}: read-only, the kernel writes it")
    return array.ctypes.data


def pointer(array) -> ctypes.c_void_p:
    """A ctypes pointer to a numpy array's data (the array must outlive its use)."""
    return ctypes.c_void_p(array.ctypes.data)
