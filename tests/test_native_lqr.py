"""fmus/native/lqr.c (the fast controller's LQR designs) against controllers/lqr.py.

Tolerances and why: the gains come from the Riccati solutions, which agree with scipy's to
~1e-12 on these designs (tests/test_native_riccati.py; the closed loops lie near the stability
boundary, which amplifies round-off); the ZOH cost uses a degree-6 Pade exponential where
scipy uses degree 13 (both ~1e-16). Measured: at most 7e-12 relative for K and Xi; held to
1e-10. The fast subsystem's A, B (one matrix inverse) to 1e-13. Relative differences are
max |a - b| / max |b|.
"""
import numpy as np
import pytest

from controllers.lqr import FastController, FastControllerParameters
from plant.parameters import PlantParameters

from . import native_loader as nl

try:
    nl.library()
except Exception as exc:
    pytest.skip(f"native sources not compiled here: {exc}", allow_module_level=True)

GAIN_TOL = 1e-10
DESIGNS = {
    "paper (continuous)": dict(),
    "practical (discrete 1 ms, hubs, R = 30)": dict(design="discrete", sample_period=1e-3, R=30.0,
                                                   plant=PlantParameters(hub_inertia=(0.05, 0.05))),
    "paper plant, discrete at 50 us": dict(design="discrete", sample_period=5e-5),
    "hubs and damping, continuous, Q = 2": dict(Q=2.0, plant=PlantParameters(hub_mass=(1.0, 2.0), hub_inertia=(0.05, 0.05),
                                                                             modal_damping=(0.01,) * 5)),
}


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


def _design_inputs(ctrl, q=None):
    model = ctrl.model
    x = np.zeros(model.layout.n)
    x[:ctrl.n_q] = ctrl.q_design if q is None else q
    return x, np.diag(model.K)


@pytest.mark.parametrize("name", list(DESIGNS))
def test_gain_matches_python_design(name):
    """M(q_design) from the numpy model, the rest in C: K, Xi, eps as FastController makes them."""
    ctrl = FastController(FastControllerParameters(**DESIGNS[name]))
    p = ctrl.params
    x, kd = _design_inputs(ctrl)
    code, K, Xi, eps, info = nl.lqr_design(ctrl.model.mass_matrix(x), kd, ctrl.n_q, p._Qm, p._Rm,
                                           0 if p.design == "continuous" else 1, p.sample_period)
    assert code == 0, nl.message(code)
    assert eps == ctrl.eps
    assert _rel(K, ctrl.K) < GAIN_TOL
    assert _rel(Xi, ctrl.Xi) < GAIN_TOL


@pytest.mark.parametrize("name", list(DESIGNS)[:2])
def test_whole_native_chain_matches_python_design(name):
    """Nothing of the numpy model: the plant set-up in C (plant_setup.c), M(q_design) by
    plant/kernel.c, the design in C; also at a rescheduled configuration."""
    ctrl = FastController(FastControllerParameters(**DESIGNS[name]))
    p = ctrl.params
    setup = nl.plant_setup(p.plant)
    for q in (ctrl.q_design, np.asarray(ctrl.q_design) + 0.3):
        x, _ = _design_inputs(ctrl, q)
        code, K, Xi, eps, info = nl.lqr_design(nl.mass_matrix(setup, x), setup["k_diag"], ctrl.n_q, p._Qm, p._Rm,
                                               0 if p.design == "continuous" else 1, p.sample_period)
        Kref, Xiref, _ = ctrl.gain_at(q)
        assert code == 0, nl.message(code)
        assert _rel(K, Kref) < GAIN_TOL
        assert _rel(Xi, Xiref) < GAIN_TOL


def test_fast_subsystem_matches_singular_perturbation():
    ctrl = FastController()
    x, kd = _design_inputs(ctrl)
    lib = nl.library()
    M = np.ascontiguousarray(ctrl.model.mass_matrix(x))
    kd = np.ascontiguousarray(kd)
    N, n1 = M.shape[0], ctrl.n_q
    n = 2 * (N - n1)
    A, B, eps = np.zeros((n, n)), np.zeros((n, n1)), nl.ctypes.c_double()
    work = np.zeros(lib.sr_lqr_work_size(N, n1))
    assert lib.sr_fast_subsystem(N, n1, nl._ptr(M), nl._ptr(kd), nl._ptr(A), nl._ptr(B), nl.ctypes.byref(eps),
                                 nl._ptr(work)) == 0
    fs = ctrl.fast_subsystem
    assert _rel(A, fs.A) < 1e-13 and _rel(B, fs.B) < 1e-13 and eps.value == fs.eps


def test_bad_design_inputs_are_refused():
    ctrl = FastController()
    p = ctrl.params
    x, kd = _design_inputs(ctrl)
    M = ctrl.model.mass_matrix(x)
    for design, Ts in ((1, 0.0), (1, -1e-3), (1, np.inf), (2, 1e-3)):
        assert nl.lqr_design(M, kd, ctrl.n_q, p._Qm, p._Rm, design, Ts)[0] == 1, (design, Ts)
    kd0 = kd.copy()
    kd0[-1] = 0.0
    assert nl.lqr_design(M, kd0, ctrl.n_q, p._Qm, p._Rm, 0, 1e-3)[0] == 1            # eps undefined
    assert nl.lqr_design(np.zeros_like(M), kd, ctrl.n_q, p._Qm, p._Rm, 0, 1e-3)[0] == 1  # M singular
    assert nl.lqr_design(M, kd, ctrl.n_q, p._Qm, -p._Rm, 0, 1e-3)[0] == 1             # R not definite
