"""fmus/native/riccati.c (CARE by the matrix sign function, DARE by the doubling algorithm)
against scipy.linalg.solve_continuous_are / solve_discrete_are.

Tolerances and why: both solvers are backward stable to about 1e-15 (each test also checks
that our relative residual is within 10x scipy's, floor 1e-13), and a residual of r moves the
solution by up to about cond(X) r. The scenarios' equations (the fast subsystem's closed loop
lies close to the imaginary axis: Cayley radius 0.9998; the 1 ms DARE's close to the unit
circle) differ from scipy by at most 9.6e-13 relative (measured), so they are held to 1e-10. The
random systems (fixed seed) are held to 1e-14 cond(X) (measured at most 2e-15 cond(X); the worst
absolute figure, 7.5e-7, is a system with cond(X) = 4e9 where scipy's own residual is 3e-8).
Relative differences are max |X - X_scipy| / max |X_scipy|.
"""
import numpy as np
import pytest
from scipy.linalg import solve_continuous_are, solve_discrete_are

from controllers.lqr import FastController, FastControllerParameters, zoh_cost
from plant.parameters import PlantParameters

from . import native_loader as nl

try:
    nl.library()
except Exception as exc:                       # no compiler: say so rather than pass
    pytest.skip(f"native sources not compiled here: {exc}", allow_module_level=True)

SCENARIO_TOL = 1e-10
RANDOM_TOL = 1e-14
RESIDUAL_FLOOR = 1e-13        # n = 12 terms of a few ulps each


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _care_residual(A, B, Q, R, X):
    G = B @ np.linalg.solve(R, B.T)
    T1, T3 = A.T @ X, X @ G @ X
    n1 = lambda M: np.abs(M).sum(0).max()
    return n1(T1 + T1.T - T3 + Q) / (2 * n1(T1) + n1(T3) + n1(Q))


def _dare_residual(A, B, Q, R, S, X):
    S = np.zeros(B.shape) if S is None else S
    F = np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A + S.T)
    T2, T3 = A.T @ X @ A, (A.T @ X @ B + S) @ F
    n1 = lambda M: np.abs(M).sum(0).max()
    return n1(T2 - T3 + Q - X) / (n1(T2) + n1(T3) + n1(Q) + n1(X))


def _fast(**kw):
    ctrl = FastController(FastControllerParameters(**kw))
    return ctrl, ctrl.fast_subsystem


PRACTICAL = dict(design="discrete", sample_period=1e-3, R=30.0, plant=PlantParameters(hub_inertia=(0.05, 0.05)))


def test_care_paper_fast_subsystem():
    """The paper's design: continuous LQR on the hub-free plant, Table 1's Q = I, R = I."""
    ctrl, fs = _fast()
    Q, R = ctrl.params._Qm, ctrl.params._Rm
    code, X, info = nl.care(fs.A, fs.B, Q, R)
    ref = solve_continuous_are(fs.A, fs.B, Q, R)
    assert code == 0, nl.message(code)
    assert fs.A.shape == (10, 10) and fs.B.shape == (10, 3)
    assert _rel(X, ref) < SCENARIO_TOL
    assert info.residual <= max(10 * _care_residual(fs.A, fs.B, Q, R, ref), RESIDUAL_FLOOR)


@pytest.mark.parametrize("config", ["practical", "paper at 50 us"])
def test_dare_scenario_sampled_design(config):
    """The practical scenario's discrete design at 1 ms (hubs 0.05, R = 30), and the paper's plant
    sampled at its 50 us step: the DARE with the ZOH cost's cross term (lqr.discrete_lqr)."""
    kw = PRACTICAL if config == "practical" else dict(design="discrete", sample_period=5e-5)
    ctrl, fs = _fast(**kw)
    p, eps = ctrl.params, ctrl.eps
    Ad, Bd, Qd, Rd, Nd = zoh_cost(fs.A / eps, fs.B / eps, p._Qm / eps, p._Rm / eps, p.sample_period)
    code, X, info = nl.dare(Ad, Bd, Qd, Rd, Nd)
    ref = solve_discrete_are(Ad, Bd, Qd, Rd, s=Nd)
    assert code == 0, nl.message(code)
    assert _rel(X, ref) < SCENARIO_TOL
    assert info.residual <= max(10 * _dare_residual(Ad, Bd, Qd, Rd, Nd, ref), RESIDUAL_FLOOR)
    assert 0.99 < info.closed_loop < 1.0             # sampled fast: the closed loop is near the unit circle


def _random_system(rng):
    n, m = int(rng.integers(2, 13)), int(rng.integers(1, 4))
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, m))
    C = rng.normal(size=(n, n))
    R = np.eye(m) + 0.1 * np.diag(rng.random(m))
    return A, B, C @ C.T, R


def test_care_random_systems():
    rng = np.random.default_rng(19)
    for _ in range(25):
        A, B, Q, R = _random_system(rng)
        code, X, info = nl.care(A, B, Q, R)
        ref = solve_continuous_are(A, B, Q, R)
        assert code == 0, nl.message(code)
        assert _rel(X, ref) <= RANDOM_TOL * max(1.0, np.linalg.cond(ref)), (A.shape, B.shape)
        assert info.residual <= max(10 * _care_residual(A, B, Q, R, ref), RESIDUAL_FLOOR)


@pytest.mark.parametrize("cross", [False, True])
def test_dare_random_systems(cross):
    rng = np.random.default_rng(20 + cross)
    for _ in range(25):
        A, B, Q, R = _random_system(rng)
        A = 1.3 * A / np.max(np.abs(np.linalg.eigvals(A)))        # unstable, stabilizable
        S = 0.1 * rng.normal(size=B.shape) if cross else None
        code, X, info = nl.dare(A, B, Q, R, S)
        ref = solve_discrete_are(A, B, Q, R, s=S)
        assert code == 0, nl.message(code)
        assert _rel(X, ref) <= RANDOM_TOL * max(1.0, np.linalg.cond(ref)), (A.shape, B.shape)
        assert info.residual <= max(10 * _dare_residual(A, B, Q, R, S, ref), RESIDUAL_FLOOR)


def test_refusals_have_their_codes():
    rot = np.array([[0.0, 1.0], [-1.0, 0.0]])
    B0, Q0, R1 = np.zeros((2, 1)), np.zeros((2, 2)), np.eye(1)
    # imaginary-axis eigenvalues, nothing to control: no stabilizing solution
    assert nl.care(rot, B0, Q0, R1)[0] in (2, 3, 4)
    # an unstable mode the input cannot reach
    A = np.diag([1.0, -1.0])
    B = np.array([[0.0], [1.0]])
    assert nl.care(A, B, np.eye(2), R1)[0] == 4
    assert nl.dare(2 * A, B, np.eye(2), R1)[0] == 3         # the doubling's H_k grows without bound
    # a rotation (unit circle), nothing to control
    assert nl.dare(rot, B0, Q0, R1)[0] == 4
    # bad input: R not positive definite, a NaN, a size 0
    assert nl.care(A, B, np.eye(2), -R1)[0] == 1
    assert nl.dare(A, B, np.eye(2), np.zeros((1, 1)))[0] == 1
    An = A.copy()
    An[0, 1] = np.nan
    assert nl.care(An, B, np.eye(2), R1)[0] == 1
    assert nl.dare(An, B, np.eye(2), R1)[0] == 1
    assert "stabilizing" in nl.message(4) and "R not positive definite" in nl.message(1)
