"""The plant's compiled kernel (plant/kernel.c) behind the interface of the numpy model.

`CompiledPlant(model)` packs what `SpaceRobotModel` precomputes (the feature tensors T_fg as
their structural nonzeros, the rotational inertias, stiffness and damping diagonals) into the
kernel's `sr_plant` struct once; `accelerations`, `mass_and_velocity_terms` and `rk4` then
cost one ctypes call each. Every array's size, dtype and contiguity is checked before its
pointer reaches the kernel (native.checked: a KernelArrayError naming the array, never a read
or write past its end); `bind_step` checks the FMU's arrays once, as they are never resized. `plant_kernel(model)` returns None when no compiled library is
available (plant/native.py says why), and callers use the numpy model.
"""
from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Optional

import numpy as np

from . import native

SOURCE = Path(__file__).resolve().parent / "kernel.c"
STEM = "srplant"

_c_int_p = ctypes.POINTER(ctypes.c_int)
_c_double_p = ctypes.POINTER(ctypes.c_double)


class _SrPlant(ctypes.Structure):
    _fields_ = [("N", ctypes.c_int), ("n1", ctypes.c_int), ("nf", ctypes.c_int), ("npairs", ctypes.c_int),
                ("f_angle", _c_int_p), ("pair_f", _c_int_p), ("pair_g", _c_int_p), ("pair_start", _c_int_p),
                ("ij", _c_int_p), ("Tr", _c_double_p), ("Ti", _c_double_p), ("R", _c_double_p),
                ("k_diag", _c_double_p), ("d_diag", _c_double_p), ("has_damping", ctypes.c_int),
                ("work", _c_double_p)]


def library():
    """(ctypes library or None, why) for the plant kernel."""
    return native.load(STEM, SOURCE)


class CompiledPlant:
    """Eq. 8 and the RK4 step of plant/integrator.py, compiled (see plant/kernel.c)."""

    def __init__(self, model, lib: ctypes.CDLL):
        self.model = model
        self.N = N = model.layout.n
        n1, nf = model.layout.n_q, model._nf
        T = model._T_mass.reshape(nf, nf, N * N)
        pf, pg, start, ij, tr, ti = [], [], [0], [], [], []
        for f in range(nf):
            for g in range(f, nf):         # T_gf = T_fg^H: the kernel needs f <= g only
                nz = np.flatnonzero(T[f, g])
                if nz.size:
                    pf.append(f); pg.append(g)
                    ij.extend(nz); tr.extend(T[f, g, nz].real); ti.extend(T[f, g, nz].imag)
                    start.append(len(ij))
        as_int = lambda a: np.ascontiguousarray(a, dtype=np.intc)
        as_dbl = lambda a: np.ascontiguousarray(a, dtype=np.float64)
        # kept as attributes: the struct points into them
        self._arrays = dict(f_angle=as_int(model._f_angle), pair_f=as_int(pf), pair_g=as_int(pg),
                            pair_start=as_int(start), ij=as_int(ij), Tr=as_dbl(tr), Ti=as_dbl(ti),
                            R=as_dbl(model._rotational), k_diag=as_dbl(model._k_diag),
                            d_diag=as_dbl(model._d_diag),
                            work=np.zeros(lib.sr_plant_work_size(N, nf)))
        a = self._arrays
        ptr = lambda arr, t: arr.ctypes.data_as(t)
        self._struct = _SrPlant(N, n1, nf, len(pf), ptr(a["f_angle"], _c_int_p), ptr(a["pair_f"], _c_int_p),
                                ptr(a["pair_g"], _c_int_p), ptr(a["pair_start"], _c_int_p), ptr(a["ij"], _c_int_p),
                                ptr(a["Tr"], _c_double_p), ptr(a["Ti"], _c_double_p), ptr(a["R"], _c_double_p),
                                ptr(a["k_diag"], _c_double_p), ptr(a["d_diag"], _c_double_p),
                                int(model._has_damping), ptr(a["work"], _c_double_p))
        self._sp = ctypes.byref(self._struct)
        self.nnz = len(ij)
        self._lib = lib
        self._rk4 = lib.sr_plant_rk4
        self._rk4.restype = ctypes.c_int
        self._rk4.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, ctypes.c_int,
                              ctypes.c_void_p)
        self._rk4_step = lib.sr_plant_step
        self._rk4_step.restype = ctypes.c_int
        self._rk4_step.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, ctypes.c_int,
                                   ctypes.c_void_p, ctypes.c_void_p)
        self._acc = lib.sr_plant_accelerations
        self._acc.restype = ctypes.c_int
        self._acc.argtypes = (ctypes.c_void_p,) * 5
        self._mc = lib.sr_plant_mass_c
        self._mc.argtypes = (ctypes.c_void_p,) * 5
        self._invariants = lib.sr_plant_invariants
        self._invariants.argtypes = (ctypes.c_void_p,) * 3
        self._a = np.empty(N)

    def accelerations(self, x, v, tau) -> np.ndarray:
        """x'' of Eq. 8 (as SpaceRobotModel.accelerations); a new array."""
        N, chk = self.N, native.checked
        x = np.ascontiguousarray(x, dtype=float)
        v = np.ascontiguousarray(v, dtype=float)
        tau = np.ascontiguousarray(tau, dtype=float)
        a = np.empty(N)
        info = self._acc(self._sp, chk("x", x, N), chk("v", v, N), chk("tau", tau, self.model.layout.n_q),
                         chk("a", a, N, True))
        if info:
            raise np.linalg.LinAlgError(f"mass matrix not positive definite (pivot {info}) at x={x!r}")
        return a

    def mass_and_velocity_terms(self, x, v):
        N, chk = self.N, native.checked
        x = np.ascontiguousarray(x, dtype=float)
        v = np.ascontiguousarray(v, dtype=float)
        M = np.empty((N, N))
        c = np.empty(N)
        self._mc(self._sp, chk("x", x, N), chk("v", v, N), chk("M", M, N * N, True), chk("c", c, N, True))
        return M, c

    def rk4(self, y, tau, h: float, n_sub: int, out: np.ndarray) -> int:
        """n_sub RK4 substeps from y into `out` (contiguous float arrays, not aliased); 0, or the
        failing Cholesky pivot + 1."""
        n, chk = 2 * self.N, native.checked
        if out is y:
            raise native.KernelArrayError("kernel arrays y and out: the same array (they may not alias)")
        return self._rk4(self._sp, chk("y", y, n), chk("tau", tau, self.model.layout.n_q), h, n_sub,
                         chk("out", out, n, True))

    def bind_step(self, y, tau, bound, scratch):
        """(sr_plant_step, struct, y, tau, bound, scratch pointers) for the FMU's fixed arrays,
        each checked here (y and scratch 2N, written; tau n_q; bound 2N): the FMU's hot path
        calls `step(sp, py, ptau, h, n_sub, pbound, pscratch)`, returning 0, the failing
        Cholesky pivot + 1, or -(i + 1) for state i beyond its bound (kernel.c)."""
        n, chk = 2 * self.N, native.checked
        if scratch is y:
            raise native.KernelArrayError("kernel arrays y and scratch: the same array (they may not alias)")
        return (self._rk4_step, self._sp, chk("y", y, n, True), chk("tau", tau, self.model.layout.n_q),
                chk("bound", bound, n), chk("scratch", scratch, n, True))


    def bind_invariants(self, y, out):
        """(sr_plant_invariants, struct, y, out pointers) for the FMU's fixed arrays, checked here
        once: `call(sp, py, pout)` writes the energy and the angular momentum of y (2N) into out
        (2), as model.energy and model.angular_momentum (tests/test_kernels.py)."""
        chk = native.checked
        return (self._invariants, self._sp, chk("y", y, 2 * self.N), chk("out", out, 2, True))

    def invariants(self, y) -> tuple:
        """(energy, angular momentum) at y = [x; v]."""
        y = np.ascontiguousarray(y, dtype=float)
        out = np.empty(2)
        call, sp, py, pout = self.bind_invariants(y, out)
        call(sp, py, pout)
        return float(out[0]), float(out[1])


def plant_kernel(model) -> Optional[CompiledPlant]:
    lib, _ = library()
    return None if lib is None else CompiledPlant(model, lib)
