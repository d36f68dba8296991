"""Builds and loads the native FMU C sources (fmus/native C files) for the tests.

plant/native.py's `load` compiles one source whose headers include no headers of ours; the
native sources are several translation units, and their headers include
plant/kernel_common.h. So this loader compiles a list of sources into one shared library, with
plant/native.py's flags, compiler and cache folder, keyed by a hash over the sources, every
header they include (followed recursively), the flags, the compiler and the platform.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Iterable, Optional, Tuple

import numpy as np

from plant import native

ROOT = Path(__file__).resolve().parents[1]
NATIVE = ROOT / "fmus" / "native"
_loaded = {}


def includes(source: Path, seen=None) -> list:
    """Every file `source` includes with #include "...", followed recursively, each once."""
    seen = [] if seen is None else seen
    for line in Path(source).read_text().splitlines():
        line = line.strip()
        if line.startswith("#include") and '"' in line:
            path = (Path(source).parent / line.split('"')[1]).resolve()
            if path not in seen:
                seen.append(path)
                includes(path, seen)
    return seen


def build(stem: str, sources: Iterable[Path], out_dir: Optional[Path] = None,
          extra_flags: Tuple[str, ...] = ()) -> Path:
    """The shared library `stem` of `sources` (cached; compiled atomically if missing)."""
    sources = [Path(s).resolve() for s in sources]
    cc = native.find_compiler()
    if cc is None:
        raise native.CompilerError("no C compiler found (set CC, or install cc/gcc/clang)")
    h = hashlib.sha256()
    for s in sources:
        h.update(s.read_bytes())
        for header in includes(s):
            h.update(header.read_bytes())
    flags = native.CFLAGS + tuple(extra_flags)
    h.update(" ".join(flags + native.LIBS).encode())
    h.update(native.compiler_version(cc).encode())
    h.update(native.platform_tag().encode())
    folder = (out_dir or native.cache_dir()) / f"{stem}-{h.hexdigest()[:16]}"
    lib = folder / native.library_name(stem)
    if lib.is_file():
        return lib
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=lib.name + ".", suffix=".tmp", dir=folder)
    os.close(fd)
    try:
        cmd = [cc, *flags, "-o", tmp, *map(str, sources), *native.LIBS]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if proc.returncode != 0:
            raise native.CompilerError(f"{' '.join(cmd)} failed: {proc.stderr.strip()[:2000]}")
        os.replace(tmp, lib)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return lib


def load(stem: str, sources: Iterable[Path]) -> ctypes.CDLL:
    """The loaded library (once per process and stem)."""
    if stem not in _loaded:
        _loaded[stem] = ctypes.CDLL(str(build(stem, sources)))
    return _loaded[stem]


# ------------------------------------------------------------------ bindings of fmus/native
# One library of every native source (and plant/kernel.c, whose sr_plant_mass_c gives the
# mass matrix the LQR design needs), and thin ctypes wrappers that return numpy arrays.
SOURCES = (NATIVE / "riccati.c", NATIVE / "lqr.c", NATIVE / "plant_setup.c", ROOT / "plant" / "kernel.c")
_dp = ctypes.POINTER(ctypes.c_double)
_ip = ctypes.POINTER(ctypes.c_int)


def library() -> ctypes.CDLL:
    return load("srnative_test", SOURCES)


class RiccatiInfo(ctypes.Structure):
    _fields_ = [("iterations", ctypes.c_int), ("residual", ctypes.c_double), ("closed_loop", ctypes.c_double)]


class PlantParams(ctypes.Structure):
    _fields_ = [("n_links", ctypes.c_int), ("modes", _ip), ("l0", ctypes.c_double), ("m0", ctypes.c_double),
                ("J0", ctypes.c_double), ("k_chi", ctypes.c_double), ("lengths", _dp), ("rho", _dp), ("EI", _dp),
                ("hub_mass", _dp), ("hub_inertia", _dp), ("modal_damping", _dp)]


class PlantDims(ctypes.Structure):
    _fields_ = [(k, ctypes.c_int) for k in ("N", "n1", "nf", "nb", "max_pairs", "max_nnz")]


class PlantSetupOut(ctypes.Structure):
    _fields_ = [("S", _dp), ("m", _dp), ("R", _dp), ("k_diag", _dp), ("d_diag", _dp), ("Tr", _dp), ("Ti", _dp),
                ("f_angle", _ip), ("pair_f", _ip), ("pair_g", _ip), ("pair_start", _ip), ("ij", _ip),
                ("nz_r", _dp), ("nz_i", _dp), ("total_mass", ctypes.c_double), ("npairs", ctypes.c_int),
                ("nnz", ctypes.c_int), ("has_damping", ctypes.c_int)]


def _d(a):
    return np.ascontiguousarray(a, dtype=np.float64)


def _ptr(a):
    return a.ctypes.data_as(_ip if a.dtype == np.intc else _dp)


def care(A, B, Q, R):
    """(code, X, info) of sr_care."""
    lib = library()
    A, B, Q, R = map(_d, (A, B, Q, R))
    n, m = B.shape
    X, work, info = np.zeros((n, n)), np.zeros(lib.sr_care_work_size(n, m)), RiccatiInfo()
    code = lib.sr_care(n, m, *map(_ptr, (A, B, Q, R, X, work)), ctypes.byref(info))
    return code, X, info


def dare(A, B, Q, R, S=None):
    """(code, X, info) of sr_dare."""
    lib = library()
    A, B, Q, R = map(_d, (A, B, Q, R))
    n, m = B.shape
    S = None if S is None else _d(S)
    X, work, info = np.zeros((n, n)), np.zeros(lib.sr_dare_work_size(n, m)), RiccatiInfo()
    code = lib.sr_dare(n, m, *map(_ptr, (A, B, Q, R)), None if S is None else _ptr(S), _ptr(X), _ptr(work),
                       ctypes.byref(info))
    return code, X, info


def message(code: int) -> str:
    lib = library()
    lib.sr_riccati_message.restype = ctypes.c_char_p
    return lib.sr_riccati_message(code).decode()


def plant_setup(params) -> dict:
    """sr_plant_setup of a plant.parameters.PlantParameters: its outputs as numpy arrays (the
    nonzero lists cut to their lengths), plus the code, total_mass, has_damping and the dims."""
    lib = library()
    keep = []

    def keep_(a, dtype=np.float64):
        a = np.ascontiguousarray(a, dtype=dtype)
        keep.append(a)
        return _ptr(a)

    modes = np.array(params.modes, dtype=np.intc)
    par = PlantParams(params.n_links, keep_(modes, np.intc), params.l0, params.m0, params.J0, params.k_chi,
                      keep_(params.lengths), keep_(params.rho), keep_(params.EI), keep_(params.hub_mass),
                      keep_(params.hub_inertia), keep_(params.modal_damping))
    d = PlantDims()
    assert lib.sr_plant_sizes(params.n_links, _ptr(modes), ctypes.byref(d)) == 0
    N, nf, nb = d.N, d.nf, d.nb
    out = dict(S=np.zeros((nb, nb)), m=np.zeros(nb), R=np.zeros((N, N)), k_diag=np.zeros(N), d_diag=np.zeros(N),
               Tr=np.zeros((nf, nf, N, N)), Ti=np.zeros((nf, nf, N, N)), f_angle=np.zeros(nf, np.intc),
               pair_f=np.zeros(d.max_pairs, np.intc), pair_g=np.zeros(d.max_pairs, np.intc),
               pair_start=np.zeros(d.max_pairs + 1, np.intc), ij=np.zeros(d.max_nnz, np.intc),
               nz_r=np.zeros(d.max_nnz), nz_i=np.zeros(d.max_nnz))
    o = PlantSetupOut(**{k: _ptr(v) for k, v in out.items()})
    work = np.zeros(lib.sr_plant_setup_work_size(params.n_links, _ptr(modes)))
    out["code"] = lib.sr_plant_setup(ctypes.byref(par), ctypes.byref(o), _ptr(work))
    for k in ("pair_f", "pair_g"):
        out[k] = out[k][:o.npairs]
    out["pair_start"] = out["pair_start"][:o.npairs + 1]
    for k in ("ij", "nz_r", "nz_i"):
        out[k] = out[k][:o.nnz]
    out.update(total_mass=o.total_mass, has_damping=bool(o.has_damping), dims=d)
    return out


def mass_matrix(setup: dict, x) -> np.ndarray:
    """M(x) by plant/kernel.c's sr_plant_mass_c on the natively set-up data (nothing of the
    numpy model): what the native fast controller's design evaluates at q_design."""
    from plant.compiled import _SrPlant
    lib = library()
    d = setup["dims"]
    N, nf = d.N, d.nf
    ints = {k: np.ascontiguousarray(setup[k], dtype=np.intc) for k in ("f_angle", "pair_f", "pair_g", "pair_start", "ij")}
    dbls = {k: _d(setup[k]) for k in ("nz_r", "nz_i", "R", "k_diag", "d_diag")}
    work = np.zeros(lib.sr_plant_work_size(N, nf))
    sp = _SrPlant(N, d.n1, nf, len(ints["pair_f"]), *(_ptr(ints[k]) for k in ("f_angle", "pair_f", "pair_g", "pair_start", "ij")),
                  *(_ptr(dbls[k]) for k in ("nz_r", "nz_i", "R", "k_diag", "d_diag")), int(setup["has_damping"]),
                  _ptr(work))
    x = _d(x)
    M, c, v = np.zeros((N, N)), np.zeros(N), np.zeros(N)
    lib.sr_plant_mass_c(ctypes.byref(sp), _ptr(x), _ptr(v), _ptr(M), _ptr(c))
    return M


def lqr_design(M, k_diag, n1: int, Q, R, design: int, Ts: float):
    """(code, K, Xi, eps, info) of sr_lqr_design."""
    lib = library()
    M, k_diag, Q, R = map(_d, (M, k_diag, Q, R))
    N = M.shape[0]
    n = 2 * (N - n1)
    K, Xi, eps = np.zeros((n1, n)), np.zeros((n, n)), ctypes.c_double()
    work, info = np.zeros(lib.sr_lqr_work_size(N, n1)), RiccatiInfo()
    code = lib.sr_lqr_design(N, n1, _ptr(M), _ptr(k_diag), _ptr(Q), _ptr(R), design, ctypes.c_double(Ts),
                             _ptr(K), _ptr(Xi), ctypes.byref(eps), _ptr(work), ctypes.byref(info))
    return code, K, Xi, eps.value, info
