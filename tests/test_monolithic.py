"""The monolithic continuous-time closed loop (orchestrator/monolithic.py): runs, energy
balance, consistency with the pure controllers. Short horizons keep it cheap."""
from __future__ import annotations

import numpy as np
import pytest

from orchestrator.monolithic import ClosedLoop, MonolithicConfig, simulate
from plant import table1


@pytest.fixture(scope="module")
def short_run():
    # 0.3 s covers the violent start (tau_c(0) ~ 60 N m on joint 2, top mode 504 rad/s)
    return simulate(MonolithicConfig(t_end=0.3, output_interval=0.005, method="BDF"))


def test_monolithic_runs_and_starts_at_table1(short_run):
    r = short_run
    assert r.success, r.message
    np.testing.assert_allclose(r.q[0], table1.Q_INITIAL, rtol=0, atol=0)
    assert r.x[0, -1] == table1.CHI_INITIAL
    assert np.all(np.isfinite(r.x)) and np.all(np.isfinite(r.tau))
    # the initial error (-0.1, 0.2, 0.3) shrinks in 0.3 s (joints fast: c2 over small inertias)
    assert np.abs(r.error[-1, 1:]).max() < np.abs(r.error[0, 1:]).max()


def test_monolithic_energy_balance(short_run):
    r = short_run
    # E(t) - E(0) = int tau . q' dt (no damping); the work is integrated with the state, so the
    # balance holds to the solver's tolerance (BDF, rtol 1e-6): measured 2.2e-6 of the energy
    # scale (2 J); 1e-5 is ~5x that, for another platform's rounding of the BDF iterations.
    scale = max(1.0, np.abs(r.energy).max(), np.abs(r.work).max())
    assert np.abs(r.energy - r.energy[0] - r.work).max() < 1e-5 * scale
    assert np.abs(r.work).max() > 1e-2    # something happened: the test can fail


def test_monolithic_torques_follow_eq21_at_the_shipped_widths(short_run):
    """The applied torques against Eq. 21 written out with the shipped numbers (joint_command
    arrangement, widths +-5 N m, unit slopes; controllers/chosen_values.py), not with the code
    that computes them: base tau0 = tau_c0 + tau_f0; joint s = tau_c + tau_f gives 0 inside
    (-5, 5) and s -+ 5 outside. The 0.3 s start visits both the band and the linear regions."""
    r = short_run
    s = r.tau_c[:, 1:] + r.tau_f[:, 1:]
    want = np.where(s >= 5.0, s - 5.0, np.where(s <= -5.0, s + 5.0, 0.0))
    np.testing.assert_allclose(r.tau[:, 0], r.tau_c[:, 0] + r.tau_f[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.tau[:, 1:], want, rtol=0, atol=1e-12)
    assert np.any(np.abs(s) < 5.0) and np.any(s >= 5.0)


def test_monolithic_rhs_matches_components():
    """The loop's right-hand side satisfies Eq. 8 assembled the other way (the plant's
    Jacobian-row forms of M and c, not the feature tensors that rhs uses), with the torques the
    controllers give; the work row is tau . q'. Tolerance 1e-10 of |tau|: the two assemblies
    agree to 1e-12 relative (tests/test_plant_model.py), times the condition of M (~1e2)."""
    cfg = MonolithicConfig(dead_zone=None)
    loop = ClosedLoop(cfg)
    y = loop.initial_state()
    rng = np.random.default_rng(0)
    y[:loop.N] += rng.normal(scale=1e-3, size=loop.N)
    y[loop.N:2 * loop.N] = rng.normal(scale=1e-2, size=loop.N)
    qd, dqd, tc, tf, tau = loop.torques(0.1, y)
    np.testing.assert_allclose(tau, tc + tf, rtol=0, atol=1e-12)     # no dead zone: plain sum
    dy = loop.rhs(0.1, y)
    np.testing.assert_allclose(dy[:loop.N], y[loop.N:2 * loop.N], rtol=0, atol=0)
    x, v, a = y[:loop.N], y[loop.N:2 * loop.N], dy[loop.N:2 * loop.N]
    m = loop.model
    generalized = np.zeros(loop.N)
    generalized[:loop.n_q] = tau
    residual = m.mass_matrix_rows(x) @ a + m.velocity_terms_rows(x, v) + m._k_diag * x - generalized
    assert np.max(np.abs(residual)) < 1e-10 * max(1.0, np.max(np.abs(tau))), residual
    assert dy[-1] == pytest.approx(tau @ y[loop.N:loop.N + loop.n_q], rel=1e-12)
