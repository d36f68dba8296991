"""The monolithic continuous-time closed loop (orchestrator/monolithic.py): runs, energy
balance, consistency with the pure controllers. Short horizons keep it cheap."""
from __future__ import annotations

import numpy as np
import pytest

from controllers.dead_zone import DeadZoneParameters, actuator_output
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
    # balance holds to the solver tolerance: rtol 1e-6 of the energy scale (a few J) -> 1e-4
    scale = max(1.0, np.abs(r.energy).max(), np.abs(r.work).max())
    assert np.abs(r.energy - r.energy[0] - r.work).max() < 1e-4 * scale
    assert np.abs(r.work).max() > 1e-2    # something happened: the test can fail


def test_monolithic_torques_consistent_with_actuator(short_run):
    r = short_run
    dz = DeadZoneParameters()
    for i in range(0, len(r.t), 10):
        np.testing.assert_allclose(r.tau[i], actuator_output(r.tau_c[i], r.tau_f[i], dz), rtol=0, atol=1e-12)


def test_monolithic_rhs_matches_components():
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
    acc = loop.model.accelerations(y[:loop.N], y[loop.N:2 * loop.N], tau)
    np.testing.assert_allclose(dy[loop.N:2 * loop.N], acc, rtol=1e-12, atol=1e-12)
    assert dy[-1] == pytest.approx(tau @ y[loop.N:loop.N + loop.n_q], rel=1e-12)
