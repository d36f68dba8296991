"""The controllers' compiled kernels (controllers/kernel.c) behind small wrappers.

Each wrapper is built from the numpy object it mirrors (SlowController, FastController,
DeadZoneParameters) and reads every constant from it (fits, gains, fuzzy centres), so the
numpy code stays the one definition and the reference the tests compare against. Inputs are
the FMUs' flat input vectors; every call writes into a caller's preallocated array. Every
array's size, dtype and contiguity is checked before its pointer reaches the kernel
(plant/native.py `checked`: a KernelArrayError naming the array and both sizes); `bind` checks
the FMU's fixed arrays once (they are updated in place, never rebound or resized).
`library()` returns (None, why) when no compiled library is available: callers then use numpy.
"""
from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Optional

import numpy as np

from plant import native
from plant.fmu_parameters import ParameterTable, kernel_switch_row

SOURCE = Path(__file__).resolve().parent / "kernel.c"
STEM = "srcontrollers"

_dp = ctypes.POINTER(ctypes.c_double)


def library():
    """(ctypes library or None, why) for the controllers' kernel."""
    return native.load(STEM, SOURCE)


def kernel_switch(what: str, carried: Optional[bool] = None) -> ParameterTable:
    """The `compiled_kernels` run setting of an FMU whose per-call math has a compiled kernel; its
    start value says whether the FMU carries one (`carried`; None: whether library() finds it,
    which inside an FMU it does only if the build compiled it)."""
    return ParameterTable([kernel_switch_row(
        f"Compute {what} with the compiled kernel this FMU carries (start value true: it carries one for the "
        "platform it was built on); false: the numpy reference path",
        library()[0] is not None if carried is None else carried)])


def _dbl(a):
    return np.ascontiguousarray(a, dtype=np.float64)


class _Struct:
    """Keeps the arrays a ctypes struct points into alive alongside it."""

    def _pack(self, struct_type, **fields):
        self._keep = {}
        values = {}
        for name, value in fields.items():
            if isinstance(value, np.ndarray):
                arr = _dbl(value)
                self._keep[name] = arr
                values[name] = arr.ctypes.data_as(_dp)
            else:
                values[name] = value
        self._struct = struct_type(**values)
        self._ref = ctypes.byref(self._struct)


def _function(lib, name, *argtypes):
    f = getattr(lib, name)
    f.restype = ctypes.c_int
    f.argtypes = argtypes
    return f


# ----------------------------------------------------------------------------- slow
class _SrSlow(ctypes.Structure):
    _fields_ = [("n1", ctypes.c_int), ("P", ctypes.c_int), ("S", _dp), ("K0", _dp), ("Kc", _dp), ("Ks", _dp),
                ("gamma", ctypes.c_int), ("dim", ctypes.c_int), ("centres", _dp), ("inv2w2", _dp),
                ("c1", ctypes.c_double), ("c2", ctypes.c_double), ("eta2", ctypes.c_double),
                ("beta1", ctypes.c_double), ("lambda1", ctypes.c_double), ("lambda2", ctypes.c_double),
                ("beta2", _dp), ("use_approximator", ctypes.c_int), ("work", _dp),
                ("robust_term", ctypes.c_int), ("robust_gain", ctypes.c_double), ("robust_width", ctypes.c_double),
                ("robust_rate_weight", ctypes.c_double)]


class CompiledSlowController(_Struct):
    """SlowController.output (Eq. 34) and .update (Eqs. 26, 35, 36, exact with held inputs) on
    u = [q, dq, qd, dqd]."""

    def __init__(self, controller, lib):
        self.controller = controller
        p, rigid, basis = controller.params, controller.rigid, controller.basis
        n1, P = controller.n_q, rigid._S.shape[0]
        work = np.zeros(lib.sr_slow_work_size(n1, P, controller.n_rules))
        self._pack(_SrSlow, n1=n1, P=P, S=rigid._S, K0=rigid._K0, Kc=rigid._Kc, Ks=rigid._Ks,
                   gamma=basis.gamma, dim=basis.dim, centres=basis.centres, inv2w2=basis._inv2w2,
                   c1=p.c1, c2=p.c2, eta2=p.eta2, beta1=p.beta1, lambda1=p.lambda1, lambda2=p.lambda2,
                   beta2=np.array(p.beta2, float), use_approximator=int(p.use_approximator), work=work,
                   robust_term=int(p.robust_term), robust_gain=p.robust_gain, robust_width=p.robust_width,
                   robust_rate_weight=p.robust_rate_weight)
        self._output = _function(lib, "sr_slow_output", *(ctypes.c_void_p,) * 4)
        self._update = _function(lib, "sr_slow_update", *(ctypes.c_void_p,) * 5)
        self._step = _function(lib, "sr_slow_step", *(ctypes.c_void_p,) * 5)
        self._derivatives = _function(lib, "sr_slow_derivatives", *(ctypes.c_void_p,) * 4)
        self._consts = np.zeros(7)
        self._consts_h = None
        self._n_state, self._n_u, self._n1 = controller.n_state, 4 * n1, n1

    def _args(self, state, u, out, out_size):
        chk = native.checked
        return chk("state", state, self._n_state), chk("u", u, self._n_u), chk("out", out, out_size, True)

    def output(self, state, u, out) -> None:
        self._output(self._ref, *self._args(state, u, out, self._n1))

    def constants(self, h: float) -> int:
        """Pointer to the exact-update constants for step h (recomputed when h changes)."""
        if h != self._consts_h:
            self._consts[:] = self.controller._step_constants(h)
            self._consts_h = h
        return self._consts.ctypes.data

    def update(self, state, u, h: float, out) -> None:
        ps, pu, po = self._args(state, u, out, self._n_state)
        self._update(self._ref, ps, pu, self.constants(h), po)

    def derivatives(self, state, u, out) -> None:
        self._derivatives(self._ref, *self._args(state, u, out, self._n_state))

    def bind(self, state, u, out, scratch):
        """(output(), step(h)) bound to fixed arrays (updated in place, so the pointers stay
        valid): the FMU's hot path. step returns 0, or the first non-finite entry + 1 (the state
        is then unchanged)."""
        chk = native.checked
        ps = chk("state", state, self._n_state, True)
        pu, po = chk("u", u, self._n_u), chk("out", out, self._n1, True)
        pscratch = chk("scratch", scratch, self._n_state, True)
        ref = self._ref
        output, step, constants = self._output, self._step, self.constants
        # (the default argument keeps this wrapper, and the arrays its struct points into, alive)
        return (lambda keep=self: output(ref, ps, pu, po)), (lambda h, keep=self: step(ref, ps, pu, constants(h), pscratch))


# ----------------------------------------------------------------------------- fast
class _SrFast(ctypes.Structure):
    _fields_ = [("n1", ctypes.c_int), ("N", ctypes.c_int), ("P", ctypes.c_int), ("S", _dp), ("coef", _dp),
                ("K", _dp), ("inv_Ktilde", _dp), ("inv_eps", ctypes.c_double), ("inv_eps2", ctypes.c_double),
                ("work", _dp)]


class CompiledFastController(_Struct):
    """FastController.output (tau_f = -K P, Eqs. 14, 16, 57) on u = [x, x', tau_c]; the gain is
    the controller's, copied by `set_gain` whenever it changes (design, rescheduling, restore)."""

    def __init__(self, controller, lib):
        self.controller = controller
        man = controller.manifold
        n1, N, P = man.n_q, man.N, man._S.shape[0]
        work = np.zeros(lib.sr_fast_work_size(n1, N, P))
        self._pack(_SrFast, n1=n1, N=N, P=P, S=man._S, coef=man._coef, K=np.array(controller.K, float),
                   inv_Ktilde=controller._inv_Ktilde, inv_eps=controller._inv_eps, inv_eps2=controller._inv_eps2,
                   work=work)
        self._output = _function(lib, "sr_fast_output", *(ctypes.c_void_p,) * 3)
        self._n_u, self._n1 = 2 * N + n1, n1

    def set_gain(self, K) -> None:
        K = np.asarray(K, dtype=float)
        if K.shape != self._keep["K"].shape:
            raise native.KernelArrayError(f"kernel array K: shape {K.shape}, the kernel reads {self._keep['K'].shape}")
        self._keep["K"][...] = K

    def output(self, u, out) -> int:
        """0, or 1 if M_ss is not positive definite at the measured q."""
        return self._output(self._ref, native.checked("u", u, self._n_u), native.checked("out", out, self._n1, True))

    def bind(self, u, out):
        """output() bound to fixed arrays: the FMU's hot path (keeps this wrapper alive)."""
        pu, po = native.checked("u", u, self._n_u), native.checked("out", out, self._n1, True)
        ref, output = self._ref, self._output
        return lambda keep=self: output(ref, pu, po)


# ----------------------------------------------------------------------------- dead zone
class _SrDeadZone(ctypes.Structure):
    _fields_ = [("n1", ctypes.c_int), ("b_l", _dp), ("b_r", _dp), ("m_l", _dp), ("m_r", _dp),
                ("arrangement", ctypes.c_int)]


class CompiledDeadZone(_Struct):
    """actuator_output (Eqs. 13, 21) on u = [tau_c, tau_f]."""

    def __init__(self, params, lib):
        from .dead_zone import ARRANGEMENTS
        self._pack(_SrDeadZone, n1=params.n_joints + 1, b_l=np.array(params.b_l), b_r=np.array(params.b_r),
                   m_l=np.array(params.m_l), m_r=np.array(params.m_r),
                   arrangement=ARRANGEMENTS.index(params.arrangement))
        self._output = _function(lib, "sr_dead_zone_output", *(ctypes.c_void_p,) * 3)
        self._n1 = params.n_joints + 1

    def output(self, u, out) -> None:
        self._output(self._ref, native.checked("u", u, 2 * self._n1), native.checked("out", out, self._n1, True))

    def bind(self, u, out):
        """output() bound to fixed arrays: the FMU's hot path (keeps this wrapper alive)."""
        pu, po = native.checked("u", u, 2 * self._n1), native.checked("out", out, self._n1, True)
        ref, output = self._ref, self._output
        return lambda keep=self: output(ref, pu, po)
