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
SOURCES = (NATIVE / "riccati.c", NATIVE / "lqr.c", NATIVE / "plant_setup.c", NATIVE / "eigen.c",
           NATIVE / "plant_checks.c", NATIVE / "rigid_fit.c", NATIVE / "slow_setup.c", NATIVE / "fast_setup.c",
           NATIVE / "controller_checks.c", ROOT / "plant" / "kernel.c")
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


def plant_struct(setup: dict):
    """(plant/kernel.c's sr_plant of the natively set-up data, the arrays it points into)."""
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
    return sp, (ints, dbls, work)


def mass_matrix(setup: dict, x) -> np.ndarray:
    """M(x) by plant/kernel.c's sr_plant_mass_c on the natively set-up data (nothing of the
    numpy model): what the native fast controller's design evaluates at q_design."""
    lib = library()
    N = setup["dims"].N
    sp, _keep = plant_struct(setup)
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


# ------------------------------------------------------------------ eigen.c, plant_checks.c
def _text(buf) -> str:
    return buf.value.decode()


def gen_eigvals(K, M):
    """(code, eigenvalues ascending) of sr_gen_sym_eigvals (K v = lambda M v)."""
    lib = library()
    K, M = _d(K), _d(M)
    n = K.shape[0]
    lam, work = np.zeros(n), np.zeros(lib.sr_gen_sym_eig_work_size(n))
    return lib.sr_gen_sym_eigvals(n, _ptr(K), _ptr(M), _ptr(lam), _ptr(work)), lam


def sym_eigvals(A):
    """(code, eigenvalues ascending) of sr_sym_eigvals."""
    lib = library()
    A = _d(A)
    n = A.shape[0]
    lam, work = np.zeros(n), np.zeros(lib.sr_sym_eig_work_size(n))
    return lib.sr_sym_eigvals(n, _ptr(A), _ptr(lam), _ptr(work)), lam


def omega_max(M, k_diag):
    """(code, omega_max) of sr_plant_omega_max."""
    lib = library()
    M, k_diag = _d(M), _d(k_diag)
    N = M.shape[0]
    out, work = ctypes.c_double(), np.zeros(lib.sr_plant_omega_work_size(N))
    code = lib.sr_plant_omega_max(N, _ptr(M), _ptr(k_diag), ctypes.byref(out), _ptr(work))
    return code, out.value


def plant_fmu_names(modes) -> list:
    """The plant FMU's Real parameter names in sr_plant_fmu_name's order."""
    lib = library()
    modes = np.array(modes, dtype=np.intc)
    buf = ctypes.create_string_buffer(64)
    names = []
    for k in range(lib.sr_plant_fmu_reals(len(modes), _ptr(modes))):
        assert lib.sr_plant_fmu_name(len(modes), _ptr(modes), k, buf, 64) == 0
        names.append(_text(buf))
    return names


def plant_fmu_check(modes, values):
    """(code, message) of sr_plant_fmu_check on the Real parameter vector `values`."""
    lib = library()
    modes, values = np.array(modes, dtype=np.intc), _d(values)
    buf = ctypes.create_string_buffer(512)
    return lib.sr_plant_fmu_check(len(modes), _ptr(modes), _ptr(values), buf, 512), _text(buf)


def plant_params_check(modes, fields: dict):
    """(code, message) of sr_plant_params_check on PlantParameters-like fields (plain values,
    per-link tuples; nothing validated on the Python side)."""
    lib = library()
    keep = []

    def arr(a, dtype=np.float64):
        a = np.ascontiguousarray(a, dtype=dtype)
        keep.append(a)
        return _ptr(a)

    f = fields
    par = PlantParams(len(modes), arr(modes, np.intc), f["l0"], f["m0"], f["J0"], f["k_chi"], arr(f["lengths"]),
                      arr(f["rho"]), arr(f["EI"]), arr(f["hub_mass"]), arr(f["hub_inertia"]), arr(f["modal_damping"]))
    buf = ctypes.create_string_buffer(512)
    return lib.sr_plant_params_check(ctypes.byref(par), buf, 512), _text(buf)


def rate_check(omega, fraction):
    lib = library()
    buf = ctypes.create_string_buffer(512)
    return lib.sr_plant_rate_check(ctypes.c_double(omega), ctypes.c_double(fraction), buf, 512), _text(buf)


def substeps(h, h_max):
    """(code, n, message) of sr_plant_substeps."""
    lib = library()
    buf, n = ctypes.create_string_buffer(512), ctypes.c_int(-7)
    code = lib.sr_plant_substeps(ctypes.c_double(h), ctypes.c_double(h_max), ctypes.byref(n), buf, 512)
    return code, n.value, _text(buf)


def plant_bounds(modes, deflection_limit, l0, lengths):
    """(code, deflection_bound, state_bound) of sr_plant_bounds."""
    lib = library()
    modes, lengths = np.array(modes, dtype=np.intc), _d(lengths)
    N = len(modes) + 2 + int(sum(modes))
    db, sb = np.zeros(N - len(modes) - 1), np.zeros(2 * N)
    code = lib.sr_plant_bounds(len(modes), _ptr(modes), ctypes.c_double(deflection_limit), ctypes.c_double(l0),
                               _ptr(lengths), _ptr(db), _ptr(sb))
    return code, db, sb


def py_repr(v) -> str:
    buf = ctypes.create_string_buffer(64)
    library().sr_py_repr(ctypes.c_double(v), buf, 64)
    return _text(buf)


def py_g(v, prec) -> str:
    buf = ctypes.create_string_buffer(64)
    library().sr_py_g(ctypes.c_double(v), prec, buf, 64)
    return _text(buf)


# ------------------------------------------------------------------ rigid_fit.c, slow_setup.c, fast_setup.c
def _mass_callback(setup: dict):
    """(function pointer, context, keep-alive) for rigid_fit.h's sr_mass_fn: plant/kernel.c's
    sr_plant_mass_c itself on the sr_plant of `setup` (its first parameter is a pointer, as the
    callback's void * is)."""
    sp, keep = plant_struct(setup)
    fn = ctypes.cast(library().sr_plant_mass_c, ctypes.c_void_p)
    return fn, ctypes.byref(sp), (sp, keep)


def rigid_fit(setup: dict, seed: int = 12345):
    """(code, S, K0, Kc, Ks, residual) of sr_angle_design and sr_rigid_fit on the plant `setup`."""
    lib = library()
    d = setup["dims"]
    n1, N = d.n1, d.N
    P = lib.sr_angle_pairs(n1)
    S, K0, Kc, Ks = np.zeros((P, n1)), np.zeros((n1, n1)), np.zeros((P, n1 * n1)), np.zeros((P, n1 * n1))
    lib.sr_angle_design(n1, ctypes.c_ulonglong(seed), _ptr(S), None)
    fn, ctx, _keep = _mass_callback(setup)
    res, work = ctypes.c_double(), np.zeros(lib.sr_rigid_fit_work_size(n1, N))
    code = lib.sr_rigid_fit(n1, N, fn, ctx, ctypes.c_ulonglong(seed), _ptr(K0), _ptr(Kc), _ptr(Ks),
                            ctypes.byref(res), _ptr(work))
    return code, S, K0, Kc, Ks, res.value


def manifold_fit(setup: dict, seed: int = 54321):
    """(code, coef, residual) of sr_manifold_fit on the plant `setup`."""
    lib = library()
    d = setup["dims"]
    n1, N = d.n1, d.N
    P = lib.sr_angle_pairs(n1)
    coef = np.zeros((1 + 2 * P, N * n1 + N * n1 * n1))
    fn, ctx, _keep = _mass_callback(setup)
    res, work = ctypes.c_double(), np.zeros(lib.sr_manifold_fit_work_size(n1, N))
    code = lib.sr_manifold_fit(n1, N, fn, ctx, ctypes.c_ulonglong(seed), _ptr(coef), ctypes.byref(res), _ptr(work))
    return code, coef, res.value


def nominal_plant(params, mass_factor, inertia_factor):
    """The PlantParameters-like fields of sr_nominal_plant's result (a dict)."""
    lib = library()
    keep = []

    def arr(a, dtype=np.float64):
        a = np.ascontiguousarray(a, dtype=dtype)
        keep.append(a)
        return _ptr(a)

    par = PlantParams(params.n_links, arr(params.modes, np.intc), params.l0, params.m0, params.J0, params.k_chi,
                      arr(params.lengths), arr(params.rho), arr(params.EI), arr(params.hub_mass),
                      arr(params.hub_inertia), arr(params.modal_damping))
    nom, rho = PlantParams(), np.zeros(params.n_links)
    lib.sr_nominal_plant(ctypes.byref(par), ctypes.c_double(mass_factor), ctypes.c_double(inertia_factor),
                         ctypes.byref(nom), _ptr(rho))
    n = params.n_links
    return dict(l0=nom.l0, m0=nom.m0, J0=nom.J0, k_chi=nom.k_chi, lengths=tuple(nom.lengths[:n]), rho=tuple(nom.rho[:n]),
                EI=tuple(nom.EI[:n]), hub_mass=tuple(nom.hub_mass[:n]), hub_inertia=tuple(nom.hub_inertia[:n]))


def fuzzy_centres(n_rules, lo, hi, dim, width):
    lib = library()
    c, iw = np.zeros((n_rules, dim)), np.zeros((n_rules, dim))
    code = lib.sr_fuzzy_centres(n_rules, ctypes.c_double(lo), ctypes.c_double(hi), dim, ctypes.c_double(width),
                                _ptr(c), _ptr(iw))
    return code, c, iw


def slow_step_constants(eta2, lambda1, lambda2, h):
    out = np.zeros(7)
    library().sr_slow_step_constants(*(ctypes.c_double(v) for v in (eta2, lambda1, lambda2, h)), _ptr(out))
    return out


def fast_constants(k_diag, n1):
    lib = library()
    k_diag = _d(k_diag)
    N = len(k_diag)
    eps, ie, ie2, ikt = ctypes.c_double(), ctypes.c_double(), ctypes.c_double(), np.zeros(N - n1)
    code = lib.sr_fast_constants(N, n1, _ptr(k_diag), ctypes.byref(eps), ctypes.byref(ie), ctypes.byref(ie2), _ptr(ikt))
    return code, eps.value, ie.value, ie2.value, ikt


def hold_spectral_radius(A, B, eps, K, h):
    lib = library()
    A, B, K = map(_d, (A, B, K))
    n, m = B.shape
    f = lib.sr_hold_spectral_radius
    f.restype = ctypes.c_double
    work = np.zeros(lib.sr_hold_work_size(n, m))
    return f(n, m, _ptr(A), _ptr(B), ctypes.c_double(eps), _ptr(K), ctypes.c_double(h), _ptr(work))


def largest_stable_step(A, B, eps, K, h_min=1e-7, h_max=1.0, rtol=1e-3):
    lib = library()
    A, B, K = map(_d, (A, B, K))
    n, m = B.shape
    f = lib.sr_largest_stable_step
    f.restype = ctypes.c_double
    work = np.zeros(lib.sr_hold_work_size(n, m))
    return f(n, m, _ptr(A), _ptr(B), ctypes.c_double(eps), _ptr(K), ctypes.c_double(h_min), ctypes.c_double(h_max),
             ctypes.c_double(rtol), _ptr(work))


# ------------------------------------------------------------------ controller_checks.c
class SlowParams(ctypes.Structure):
    _fields_ = [(k, ctypes.c_double) for k in ("c1", "c2", "eta2", "beta1", "beta2", "lambda1", "lambda2")] + \
               [("n_rules", ctypes.c_int), ("use_approximator", ctypes.c_int)] + \
               [(k, ctypes.c_double) for k in ("fuzzy_centre_min", "fuzzy_centre_max", "fuzzy_width",
                                               "nominal_mass_factor", "nominal_inertia_factor")] + \
               [("robust_term", ctypes.c_int), ("robust_gain", ctypes.c_double), ("robust_width", ctypes.c_double),
                ("robust_rate_weight", ctypes.c_double)]


class FastParams(ctypes.Structure):
    _fields_ = [("Q", ctypes.c_double), ("R", ctypes.c_double), ("design", ctypes.c_int),
                ("sample_period", ctypes.c_double), ("reschedule_interval", ctypes.c_double), ("q_design", _dp)]


def _plant_copy(modes, fields: dict, keep: list):
    """PlantParams of PlantParameters-like `fields` (missing ones at PlantParameters' defaults,
    as PlantParameters.nested_in takes them), the arrays kept alive in `keep`."""
    from plant.parameters import PlantParameters
    d = PlantParameters.for_structure(modes)
    f = {k: getattr(d, k) for k in ("l0", "m0", "J0", "k_chi", "lengths", "rho", "EI", "hub_mass", "hub_inertia",
                                    "modal_damping")}
    f.update(fields)

    def arr(a, dtype=np.float64):
        a = np.ascontiguousarray(a, dtype=dtype)
        keep.append(a)
        return _ptr(a)

    return PlantParams(len(modes), arr(modes, np.intc), f["l0"], f["m0"], f["J0"], f["k_chi"], arr(f["lengths"]),
                       arr(f["rho"]), arr(f["EI"]), arr(f["hub_mass"]), arr(f["hub_inertia"]), arr(f["modal_damping"]))


def slow_check(modes, values: dict, plant_fields: dict):
    """(code, message) of sr_slow_check: `values` the controller's own FMU values, `plant_fields`
    its plant copy's fields."""
    keep, buf = [], ctypes.create_string_buffer(512)
    s = SlowParams(**{k: values[k] for k, _ in SlowParams._fields_})
    plant = _plant_copy(modes, plant_fields, keep)
    return library().sr_slow_check(ctypes.byref(s), ctypes.byref(plant), buf, 512), _text(buf)


def fast_check(modes, values: dict, plant_fields: dict):
    """(code, message) of sr_fast_check (values: Q R design sample_period reschedule_interval
    q_design0..)."""
    keep, buf = [], ctypes.create_string_buffer(512)
    qd = np.array([values[f"q_design{i}"] for i in range(len(modes) + 1)], dtype=float)
    keep.append(qd)
    f = FastParams(values["Q"], values["R"], values["design"], values["sample_period"], values["reschedule_interval"],
                   _ptr(qd))
    plant = _plant_copy(modes, plant_fields, keep)
    return library().sr_fast_check(ctypes.byref(f), ctypes.byref(plant), buf, 512), _text(buf)
