"""Pure-model tests of controllers/ (dead zone, fuzzy basis, LQR, fast and slow controllers,
reference). Each tolerance is stated next to its reason; random seeds are fixed."""
from __future__ import annotations

import ast
import math
import pathlib

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from controllers.dead_zone import DeadZoneParameters, actuator_output, dead_zone, dead_zone_difference
from controllers.dsc import SlowController, SlowControllerParameters, _int_exp, nominal_plant_parameters
from controllers.fuzzy import FuzzyBasis
from controllers.lqr import (FastController, FastControllerParameters, continuous_lqr, discrete_lqr)
from controllers.reference import Reference, ReferenceParameters
from controllers.rigid import FastRigidModel
from plant import table1
from plant.model import SpaceRobotModel
from plant.parameters import ParameterError, PlantParameters
from plant.singular_perturbation import RigidModel

QD = np.array(table1.Q_DESIRED)
Q0 = np.array(table1.Q_INITIAL)


# ============================================================== dead zone (Eqs. 19-22)
DZ = dict(b_l=(-2.0, -3.0), b_r=(1.0, 4.0), m_l=(0.5, 2.0), m_r=(1.5, 0.8))


@pytest.mark.parametrize("arrangement", ["slow_command", "joint_command"])
def test_dead_zone_static_map_every_region_and_boundaries(arrangement):
    p = DeadZoneParameters(**DZ, arrangement=arrangement)
    # joint 1: b_l=-2, b_r=1, m_l=0.5, m_r=1.5 ; joint 2: b_l=-3, b_r=4, m_l=2, m_r=0.8
    cases = [  # (tau1, expected D1), (tau2, expected D2)
        ((-5.0, 0.5 * (-5.0 + 2.0)), (-10.0, 2.0 * (-10.0 + 3.0))),   # left region
        ((-2.0, 0.0), (-3.0, 0.0)),                                      # exactly on b_l
        ((0.0, 0.0), (0.0, 0.0)),                                        # inside
        ((-1.999, 0.0), (3.999, 0.0)),                                   # inside, near edges
        ((1.0, 0.0), (4.0, 0.0)),                                        # exactly on b_r
        ((3.0, 1.5 * (3.0 - 1.0)), (9.0, 0.8 * (9.0 - 4.0))),           # right region
    ]
    for (t1, d1), (t2, d2) in cases:
        tau_r = np.array([t1, t2])
        # exact arithmetic of Eq. 21: equality to 1e-15 (one rounding of m*(t-b))
        np.testing.assert_allclose(dead_zone(tau_r, p), [d1, d2], rtol=0, atol=1e-15)
        np.testing.assert_allclose(dead_zone_difference(tau_r, p), tau_r - np.array([d1, d2]), atol=1e-15)
        # base channel: no dead zone, in both arrangements
        tau_c = np.array([0.3, t1, t2])
        tau_f = np.zeros(3)
        np.testing.assert_allclose(actuator_output(tau_c, tau_f, p), [0.3, d1, d2], atol=1e-15)


def test_dead_zone_continuous_at_boundaries():
    p = DeadZoneParameters(**DZ)
    for b in (p.b_l, p.b_r):
        eps = 1e-12
        lo, hi = dead_zone(np.array(b) - eps, p), dead_zone(np.array(b) + eps, p)
        assert np.all(np.abs(hi - lo) < 1e-11)   # Lipschitz constant max(m) = 2: jump <= 2*2e-12


def test_actuator_arrangements_differ_as_documented():
    p_s = DeadZoneParameters(**DZ, arrangement="slow_command")
    p_j = DeadZoneParameters(**DZ, arrangement="joint_command")
    tau_c = np.array([2.0, 0.5, 3.0])     # both joints inside their dead zones
    tau_f = np.array([0.1, 1.0, 2.0])
    # slow_command: tau = [tau_c0; D(tau_c_r)] + tau_f = [2.1, 0 + 1, 0 + 2]
    np.testing.assert_allclose(actuator_output(tau_c, tau_f, p_s), [2.1, 1.0, 2.0], atol=1e-15)
    # joint_command: tau = [tau_c0 + tau_f0; D(tau_c_r + tau_f_r)] = [2.1, D1(1.5), D2(5)]
    np.testing.assert_allclose(actuator_output(tau_c, tau_f, p_j), [2.1, 1.5 * 0.5, 0.8 * 1.0], atol=1e-15)


def test_dead_zone_vectorized_random():
    rng = np.random.default_rng(0)
    p = DeadZoneParameters(**DZ)
    T = rng.uniform(-10, 10, size=(200, 2))
    D = dead_zone(T, p)
    for t, d in zip(T, D):
        for i in range(2):
            exp = (p.m_r[i] * (t[i] - p.b_r[i]) if t[i] >= p.b_r[i]
                   else p.m_l[i] * (t[i] - p.b_l[i]) if t[i] <= p.b_l[i] else 0.0)
            assert d[i] == pytest.approx(exp, abs=1e-14)


@pytest.mark.parametrize("field,value", [("b_l", (0.0, -1.0)), ("b_l", (-1.0, 0.5)),
                                         ("b_r", (1.0, 0.0)), ("b_r", (-1.0, 1.0)),
                                         ("m_l", (1.0, 0.0)), ("m_r", (-1.0, 1.0)),
                                         ("m_l", (math.nan, 1.0)), ("arrangement", "both")])
def test_dead_zone_invalid_parameters(field, value):
    kw = dict(DZ)
    kw[field] = value
    with pytest.raises(ParameterError, match=field):
        DeadZoneParameters(**kw)


# ============================================================== fuzzy basis (Eqs. 30-31)
def test_fuzzy_basis_against_eq30_by_hand():
    centres = np.array([[0.0, 1.0], [1.0, -1.0], [2.0, 0.5]])
    widths = np.array([[1.0, 0.5], [2.0, 1.0], [0.7, 0.3]])
    A = np.array([0.4, 0.2])
    mu = np.exp(-(A - centres) ** 2 / (2 * widths**2))     # Eq. 31
    prod = mu.prod(axis=1)
    expected = prod / prod.sum()                              # Eq. 30
    O = FuzzyBasis(centres, widths)(A)
    np.testing.assert_allclose(O, expected, rtol=1e-13)      # same formula, rounding only
    assert np.all(O > 0)
    assert O.sum() == pytest.approx(1.0, abs=1e-15)


def test_fuzzy_basis_positive_normalized_random_and_far_inputs():
    rng = np.random.default_rng(1)
    basis = FuzzyBasis(np.linspace(-2, 2, 5), 1.0, dim=12)
    for _ in range(50):
        O = basis(rng.normal(scale=2.0, size=12))
        assert np.all(O > 0) and abs(O.sum() - 1) < 1e-14
    for far in (1e3, -1e4, 1e150):
        O = basis(np.full(12, far))
        assert np.all(np.isfinite(O)) and abs(O.sum() - 1) < 1e-14
    # far on the positive side: the rule nearest (centre 2) takes all the weight
    O = basis(np.full(12, 100.0))
    assert O[-1] == pytest.approx(1.0, abs=1e-12)


def test_fuzzy_basis_invalid():
    with pytest.raises(ParameterError, match="fuzzy_widths"):
        FuzzyBasis(np.zeros((2, 3)), 0.0)
    with pytest.raises(ParameterError, match="fuzzy_centres"):
        FuzzyBasis(np.zeros((0, 3)), 1.0)


# ============================================================== LQR (Eqs. 55-58)
@pytest.fixture(scope="module")
def fast_sub():
    return RigidModel(SpaceRobotModel()).fast_subsystem(QD)


def test_continuous_lqr_riccati_residual_and_hurwitz(fast_sub):
    A, B = fast_sub.A, fast_sub.B
    Q, R = np.eye(A.shape[0]), np.eye(B.shape[1])
    K, Xi = continuous_lqr(A, B, Q, R)
    res = Xi @ A + A.T @ Xi - Xi @ B @ np.linalg.solve(R, B.T @ Xi) + Q
    # relative residual: solve_continuous_are is backward stable, ~1e-13 for this conditioning
    assert np.abs(res).max() / np.abs(Xi).max() < 1e-9
    assert np.all(np.linalg.eigvals(Xi) > 0)
    ev = np.linalg.eigvals(A - B @ K)
    assert ev.real.max() < 0
    # the paper's design has a fast real pole: about -7,900 rad/s in real time (lambda / eps)
    assert -9000 < ev.real.min() / fast_sub.eps < -7000


def test_continuous_lqr_scalar_closed_form():
    a, b, q, r = 0.7, 2.0, 3.0, 0.5
    K, Xi = continuous_lqr([[a]], [[b]], [[q]], [[r]])
    xi = r * (a + math.sqrt(a * a + b * b * q / r)) / b**2      # positive root of 2 a x - b^2 x^2/r + q = 0
    assert Xi[0, 0] == pytest.approx(xi, rel=1e-12)
    assert K[0, 0] == pytest.approx(b * xi / r, rel=1e-12)


def test_discrete_lqr_stable_at_1ms_and_tends_to_continuous(fast_sub):
    A, B, eps = fast_sub.A, fast_sub.B, fast_sub.eps
    Q, R = np.eye(A.shape[0]), np.eye(B.shape[1])
    Kd, Xid = discrete_lqr(A, B, Q, R, 1e-3, eps)
    # ZOH closed loop in real time at 1 ms
    n = A.shape[0]
    F = np.zeros((n + 3, n + 3)); F[:n, :n] = A / eps; F[:n, n:] = B / eps
    E = expm(F * 1e-3)
    Ad, Bd = E[:n, :n], E[:n, n:]
    rho = np.abs(np.linalg.eigvals(Ad - Bd @ Kd)).max()
    assert rho < 1.0
    # the continuous gain applied with a ZOH at 1 ms: its fast real pole (-7,900 rad/s, 7.9 per
    # sample) makes the sampled loop unstable; the discrete design is the remedy.
    Kc, Xic = continuous_lqr(A, B, Q, R)
    assert np.abs(np.linalg.eigvals(Ad - Bd @ Kc)).max() > 1.0
    # Ts -> 0: the discrete Riccati solution tends to the continuous one (O(Ts) difference;
    # at Ts = 1 us the fast pole gives 7.9e-3 per sample: 5 % is a loose bound)
    Kd2, Xid2 = discrete_lqr(A, B, Q, R, 1e-6, eps)
    assert np.abs(Xid2 - Xic).max() / np.abs(Xic).max() < 0.05
    assert np.abs(Kd2 - Kc).max() / np.abs(Kc).max() < 0.05


def test_discrete_lqr_scalar_real_time_limit():
    # eps = 1: (A, B) are already real-time. a = 0, b = 1, q = r = 1 -> K_c = 1.
    Kd, _ = discrete_lqr([[0.0]], [[1.0]], [[1.0]], [[1.0]], 1e-4)
    assert Kd[0, 0] == pytest.approx(1.0, rel=1e-3)     # O(Ts) = 1e-4 deviation


@pytest.mark.parametrize("field,kw", [("Q", dict(Q=-1.0)), ("R", dict(R=0.0)), ("R", dict(R=-2.0)),
                                      ("Q", dict(Q=np.diag([1.0] * 9 + [-1e-3]))),
                                      ("R", dict(R=np.array([[1.0, 2.0], [2.0, 1.0]]))),
                                      ("design", dict(design="hybrid")),
                                      ("sample_period", dict(sample_period=0.0)),
                                      ("reschedule_interval", dict(reschedule_interval=-1.0))])
def test_fast_parameters_invalid(field, kw):
    with pytest.raises(ParameterError, match=field):
        FastControllerParameters(**kw)


def test_fast_parameters_Q_psd_allowed():
    FastControllerParameters(Q=0.0)      # zero is PSD: allowed by Eq. 56
    FastControllerParameters(Q=np.diag([1.0] * 9 + [0.0]))


# ============================================================== fast controller on Eqs. 17-18
def _fast_energy(fs, P):
    nd = fs.N_ff.shape[0]
    p1, p2 = P[:nd], P[nd:]
    # Eq. 18 with tau_f = 0 conserves 1/2 p2' N_ff^-1 p2 + 1/2 p1' K~ p1 (N_ff, K~ SPD)
    return 0.5 * p2 @ np.linalg.solve(fs.N_ff, p2) + 0.5 * p1 @ fs.K_tilde @ p1


def test_fast_controller_damps_linear_fast_subsystem():
    fc = FastController(q_design=QD)
    fs = fc.fast_subsystem
    eps, nd = fc.eps, fc.n_delta
    # The controller's map P -> tau_f probed through its public output at rest (q' = 0,
    # tau_c = 0, so z_bar = 0 and delta = eps^2 p1, delta' = eps p2): it must be linear.
    I = np.eye(2 * nd)
    G = np.column_stack([fc.output(QD, np.zeros(3), eps**2 * e[:nd], eps * e[nd:], np.zeros(3)) for e in I])
    rng = np.random.default_rng(2)
    P0 = rng.normal(size=2 * nd)
    np.testing.assert_allclose(G @ P0, fc.output(QD, np.zeros(3), eps**2 * P0[:nd], eps * P0[nd:], np.zeros(3)),
                               rtol=1e-10, atol=1e-10)
    T = 1.0   # s, real time: dP/dt = (A P + B tau_f) / eps (Eqs. 17-18 in real time)
    E0 = _fast_energy(fs, P0)
    open_ = _fast_energy(fs, expm(fs.A * T / eps) @ P0) / E0
    closed = _fast_energy(fs, expm((fs.A + fs.B @ G) * T / eps) @ P0) / E0
    # open loop: undamped, the energy is conserved (expm accuracy ~1e-12 relative)
    assert open_ == pytest.approx(1.0, abs=1e-9)
    # closed loop: measured E(1 s)/E(0) = 2.4e-9; the slowest closed-loop pole (-7.9 rad/s real
    # time) bounds the decay by exp(-2*7.9) = 1.4e-7 up to transient growth; require 1e-5
    assert closed < 1e-5 * open_


def test_fast_controller_output_is_minus_K_P_and_z_bar_matches_eq14():
    fc = FastController()
    rigid = RigidModel(SpaceRobotModel())
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = QD + rng.normal(scale=0.3, size=3)
        dq = rng.normal(size=3)
        tau_c = rng.normal(scale=5, size=3)
        delta, ddelta = rng.normal(scale=1e-3, size=5), rng.normal(scale=1e-2, size=5)
        zb = rigid.z_bar(q, dq, tau_c)
        # the Schur form vs N = M^-1 blocks: both O(cond(M)) rounding, cond ~ 1e5
        np.testing.assert_allclose(fc.z_bar(q, dq, tau_c), zb, rtol=1e-8, atol=1e-10 * np.abs(zb).max())
        x = np.concatenate([q, delta]); v = np.concatenate([dq, ddelta])
        P = rigid.fast_state_from_plant(x, v, zb)
        np.testing.assert_allclose(fc.output(q, dq, delta, ddelta, tau_c), -fc.K @ P,
                                   rtol=1e-8, atol=1e-9 * np.abs(fc.K @ P).max())


def test_fast_controller_reschedules_at_interval():
    fc = FastController(FastControllerParameters(reschedule_interval=0.5), q_design=QD)
    K0 = fc.K.copy()
    assert not fc.maybe_reschedule(0.2, Q0)
    assert fc.maybe_reschedule(0.5, Q0)
    assert np.abs(fc.K - K0).max() > 1e-3 * np.abs(K0).max()     # Q0 differs from QD by 0.3 rad
    np.testing.assert_allclose(fc.K, FastController(q_design=Q0).K, rtol=1e-10)
    assert not fc.maybe_reschedule(0.9, Q0)
    assert fc.maybe_reschedule(1.0, Q0) and fc.n_reschedules == 2
    assert not FastController().maybe_reschedule(100.0, Q0)      # interval 0: fixed gain
    saved = fc.gain_state()
    fc.maybe_reschedule(1.5, QD)
    fc.restore_gain_state(saved)
    np.testing.assert_array_equal(fc.K, saved[0])
    assert fc.n_reschedules == 2 and not fc.maybe_reschedule(1.2, QD) and fc.maybe_reschedule(1.5, QD)


# ============================================================== rigid model used by the DSC
def test_fast_rigid_model_matches_plant_rigid_model():
    nom = nominal_plant_parameters()
    fr = FastRigidModel(nom)
    rm = RigidModel(SpaceRobotModel(nom))
    rng = np.random.default_rng(4)
    for _ in range(10):
        q, dq, w = rng.uniform(-3, 3, 3), rng.normal(size=3), rng.normal(size=3)
        M, h = fr.M_h(q, dq)
        M2, h2 = rm.M_h(q, dq)
        # same model, different arithmetic: relative 1e-11 of the largest entry (~50 kg m^2)
        np.testing.assert_allclose(M, M2, atol=1e-11 * np.abs(M2).max())
        np.testing.assert_allclose(h, h2, atol=1e-11 * np.abs(M2).max() * (1 + np.abs(dq).max()))
        M3, hw = fr.M_and_hw(q, dq, w)
        np.testing.assert_allclose(hw, h2 @ w, atol=1e-11 * np.abs(M2).max() * (1 + np.abs(dq).max()) * np.abs(w).max())


# ============================================================== slow controller (Eqs. 24-36)
def test_slow_parameters_defaults_from_table1():
    p = SlowControllerParameters()
    assert (p.c1, p.c2, p.beta1, p.lambda1, p.lambda2, p.n_rules) == (
        table1.C1, table1.C2, table1.BETA1, table1.LAMBDA1, table1.LAMBDA2, table1.N_RULES)
    assert p.beta2 == (table1.BETA2,) * 3
    assert p.nominal_plant != PlantParameters()    # the nominal model differs from the truth


@pytest.mark.parametrize("field,value", [("c1", 0.0), ("c2", -1.0), ("eta2", 0.0), ("eta2", -0.01),
                                         ("beta1", 0.0), ("beta2", -0.01), ("beta2", (0.01, 0.0, 0.01)),
                                         ("lambda1", 0.0), ("lambda2", -1.0), ("n_rules", 0),
                                         ("c1", math.inf), ("fuzzy_widths", 0.0)])
def test_slow_parameters_invalid(field, value):
    with pytest.raises(ParameterError, match=field):
        SlowControllerParameters(**{field: value})


def test_slow_initial_state_eq26():
    sc = SlowController()
    dqd = np.array([0.1, 0.2, 0.3])
    s = sc.initial_state(Q0, np.zeros(3), QD, dqd)
    v2d, W, mu = sc.split(s)
    np.testing.assert_allclose(v2d, dqd - table1.C1 * (Q0 - QD), rtol=1e-15)
    assert not W.any() and not mu.any()


def test_slow_output_eq34_by_hand():
    sc = SlowController()
    p = sc.params
    rng = np.random.default_rng(5)
    q, dq, qd, dqd = Q0, rng.normal(size=3), QD, rng.normal(size=3)
    s = rng.normal(size=sc.n_state)
    v2d, W, mu = sc.split(s)
    M, h = RigidModel(SpaceRobotModel(p.nominal_plant)).M_h(q, dq)
    s1 = q - qd
    v2t = dqd - p.c1 * s1
    s2 = dq - v2d
    O = sc.basis(np.concatenate([q, dq, qd, dqd]))
    tau = -p.c2 * s2 - s1 - W.T @ O - mu + h @ v2d + M @ ((v2t - v2d) / p.eta2)
    # independent path (plant's Christoffel h and M): relative 1e-10 of the largest term
    np.testing.assert_allclose(sc.output(s, q, dq, qd, dqd), tau, atol=1e-10 * np.abs(tau).max())
    woafa = SlowController(SlowControllerParameters(use_approximator=False))
    np.testing.assert_allclose(woafa.output(s, q, dq, qd, dqd), tau + W.T @ O + mu, atol=1e-10 * np.abs(tau).max())
    assert not woafa.derivatives(s, q, dq, qd, dqd)[sc._sl_W].any()


def _held_reference(sc, s0, inputs, h):
    sol = solve_ivp(lambda t, s: sc.derivatives(s, *inputs), (0, h), s0, method="DOP853",
                    rtol=1e-12, atol=1e-14)
    return sol.y[:, -1]


@pytest.mark.parametrize("h", [5e-5, 1e-3, 0.5])
def test_slow_update_is_exact_with_inputs_held(h):
    sc = SlowController()
    rng = np.random.default_rng(6)
    inputs = (Q0 + rng.normal(scale=0.1, size=3), rng.normal(size=3), QD, rng.normal(scale=0.1, size=3))
    s0 = rng.normal(size=sc.n_state)
    exact = sc.update(s0, *inputs, h)
    ref = _held_reference(sc, s0, inputs, h)
    # DOP853 at rtol 1e-12: agreement to 1e-10 relative to the state's size
    np.testing.assert_allclose(exact, ref, rtol=0, atol=1e-10 * max(1.0, np.abs(ref).max()))


def test_int_exp_closed_form_and_limits():
    for a, b, h in [(0.01, 100.0, 0.3), (100.0, 0.01, 0.3), (0.01, 0.0, 5e-5), (2.0, 2.0, 0.7), (0.0, 0.0, 1.0)]:
        exact = h * math.exp(-a * h) if a == b else (math.exp(-b * h) - math.exp(-a * h)) / (a - b)
        assert _int_exp(a, b, h) == pytest.approx(exact, rel=1e-12)
    assert _int_exp(0.01, 0.01 + 1e-12, 1.0) == pytest.approx(math.exp(-0.01), rel=1e-12)


def test_leakage_with_s2_zero():
    sc = SlowController()
    p = sc.params
    rng = np.random.default_rng(7)
    q, qd, dqd = Q0, QD, np.zeros(3)
    s0 = rng.normal(size=sc.n_state)
    v2t = dqd - p.c1 * (q - qd)
    s0[sc._sl_v2d] = v2t          # filter at rest: v2d = v2~ keeps s2 = 0 for all time
    dq = v2t                       # s2 = v2 - v2d = 0
    d = sc.derivatives(s0, q, dq, qd, dqd)
    v2d0, W0, mu0 = sc.split(s0)
    np.testing.assert_allclose(d[sc._sl_W], -p.lambda1 * W0.ravel(), rtol=1e-14)
    np.testing.assert_allclose(d[sc._sl_mu], -p.lambda2 * mu0, rtol=1e-14)
    assert np.abs(d[sc._sl_v2d]).max() == 0.0
    for h in (1e-3, 10.0):
        _, W, mu = sc.split(sc.update(s0, q, dq, qd, dqd, h))
        np.testing.assert_allclose(W, W0 * math.exp(-p.lambda1 * h), rtol=1e-13)
        np.testing.assert_allclose(mu, mu0 * math.exp(-p.lambda2 * h), rtol=1e-13)


# --- the slow controller closing the loop on the rigid slow subsystem (Eq. 15/19) -------------
def _rigid_closed_loop(sc, plant_rigid, dz=None, t_end=20.0):
    ref = Reference()
    qd, dqd, _ = ref.at(0.0)
    n1 = 3
    y0 = np.concatenate([Q0, np.zeros(3), sc.initial_state(Q0, np.zeros(3), qd, dqd)])

    def rhs(t, y):
        q, dq, s = y[:n1], y[n1:2 * n1], y[2 * n1:]
        tau_c = sc.output(s, q, dq, qd, dqd)
        tau = tau_c.copy()
        if dz is not None:
            tau[1:] = dead_zone(tau_c[1:], dz)           # Eq. 19: tau_s = [tau_0; D(tau_r)]
        M, h = plant_rigid.M_h(q, dq)
        return np.concatenate([dq, np.linalg.solve(M, tau - h @ dq), sc.derivatives(s, q, dq, qd, dqd)])

    t_eval = np.linspace(0, t_end, int(t_end * 20) + 1)
    sol = solve_ivp(rhs, (0, t_end), y0, method="LSODA", t_eval=t_eval, rtol=1e-8, atol=1e-10)
    assert sol.success
    return sol.t, sol.y[:n1].T - qd


@pytest.fixture(scope="module")
def nominal_rigid():
    return FastRigidModel(nominal_plant_parameters())


def test_slow_controller_exponential_tracking_on_nominal_rigid_plant(nominal_rigid):
    # plant = the controller's own nominal rigid model: T_Delta = 0, no dead zone (Eq. 41)
    sc = SlowController(SlowControllerParameters(use_approximator=False))
    t, e = _rigid_closed_loop(sc, nominal_rigid)
    lam_max = np.linalg.eigvalsh(nominal_rigid.M_ss(QD)).max()
    rate_pred = table1.C2 / lam_max                       # ~0.4 1/s (Eq. 41: M s2' = -c2 s2 - ...)
    sel = (t >= 5) & (t <= 15)
    rate = -np.polyfit(t[sel], np.log(np.abs(e[sel, 0])), 1)[0]
    # the s1-s2 coupling shifts the slow eigenvalue by ~1/(c1 lam_max) relative (0.2 %), the
    # mass matrix varies along the path: 10 % agreement
    assert rate == pytest.approx(rate_pred, rel=0.10)
    assert 0.3 < rate < 0.5
    assert np.abs(e[-1]).max() < 1e-4


def test_approximator_beats_dead_zone_on_rigid_plant(nominal_rigid):
    # +-5 N m dead zone on the joint channels (Eq. 19), rigid plant = nominal model
    dz = DeadZoneParameters(b_l=(-5.0, -5.0), b_r=(5.0, 5.0), m_l=(1.0, 1.0), m_r=(1.0, 1.0))
    rms, peak = {}, {}
    for appr in (False, True):
        sc = SlowController(SlowControllerParameters(use_approximator=appr))
        t, e = _rigid_closed_loop(sc, nominal_rigid, dz=dz)
        late = e[t >= 15]
        rms[appr] = np.sqrt(np.mean(late**2, axis=0))
        peak[appr] = np.abs(late).max(axis=0)
    # without the approximator the joints stop where |tau_c| ~ (1 + c1 c2) |s1| enters the dead
    # zone: 5/201 = 0.0249 rad (measured 0.0249, 0.0249; 2 % for the v2d lag)
    np.testing.assert_allclose(peak[False][1:], 5.0 / (1 + table1.C1 * table1.C2), rtol=0.02)
    # with it, the leaky-integral W, mu terms push the command out of the dead zone, but with a
    # frictionless joint this becomes a hunting limit cycle of about the same PEAK amplitude
    # (measured 0.022, 0.027 rad): only the RMS error over [15, 20] s is smaller, measured by
    # factors 1.9 (joint 1) and 1.65 (joint 2); 1.4 leaves margin for solver differences.
    assert np.all(rms[False][1:] / rms[True][1:] > 1.4), (rms, peak)
    assert np.all(peak[True][1:] > 0.5 * peak[False][1:])   # the limit cycle, documented above


# ============================================================== reference
def test_reference_profiles():
    r = Reference(ReferenceParameters(profile="constant"))
    qd, dqd, ddqd = r.at(3.0)
    np.testing.assert_array_equal(qd, QD)
    assert not dqd.any() and not ddqd.any()
    r = Reference(ReferenceParameters(profile="quintic", duration=4.0))
    np.testing.assert_allclose(r.at(0.0)[0], Q0, rtol=1e-15)
    np.testing.assert_allclose(r.at(4.0)[0], QD, rtol=1e-15)
    np.testing.assert_allclose(r.at(9.0)[0], QD, rtol=1e-15)
    np.testing.assert_allclose(r.at(2.0)[0], 0.5 * (Q0 + QD), rtol=1e-14)   # symmetric profile
    for t in (0.0, 4.0):
        assert np.abs(r.at(t)[1]).max() < 1e-15 and np.abs(r.at(t)[2]).max() < 1e-14
    # derivatives consistent: central differences, O(h^2) with h = 1e-5
    h = 1e-5
    np.testing.assert_allclose((r.at(1.3 + h)[0] - r.at(1.3 - h)[0]) / (2 * h), r.at(1.3)[1], atol=1e-8)
    np.testing.assert_allclose((r.at(1.3 + h)[1] - r.at(1.3 - h)[1]) / (2 * h), r.at(1.3)[2], atol=1e-7)
    with pytest.raises(ParameterError, match="profile"):
        ReferenceParameters(profile="cubic")
    with pytest.raises(ParameterError, match="duration"):
        ReferenceParameters(duration=0.0)


# ============================================================== layering
def test_controllers_import_no_fmi():
    root = pathlib.Path(__file__).resolve().parents[1] / "controllers"
    for f in root.glob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for n in names:
                assert not n.split(".")[0] in ("fmpy", "pythonfmu"), (f.name, n)
