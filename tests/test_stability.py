"""Stable communication steps (orchestrator/stability.py): the linearized sampled loop, and its
limit checked against co-simulations of the built FMUs on both sides.

Co-simulation checks near the set-point use a negligible dead zone (+-1e-6 N m) and start
1e-3 rad off q_d: the analysis is about the loop outside the dead band (the dead zone replaced
by its slope), and with the real +-5 N m band a 1e-3 rad offset would sit inside it, where the
joint loops are open. Horizons are counted in steps (what the growth of a mode depends on).

Criterion, with A0 = max |tau(t_0)| (the torque the initial offset commands):
- at 0.9 x the limit every mode decays: max |tau| over the run <= 1.1 A0 (Jacobi repeats tau(t_0)
  at t_1 and then moves by rounding-level amounts; measured 1.0003 A0) and over the last tenth
  <= A0 (measured 0.1-0.4 A0);
- at 1.1 x the limit the set-point is unstable: the plant's divergence checks trip, or
  max |tau| >= 1e3 A0. The analysis predicts rho >= 1.02 per step there, so a linear mode grows
  by 1.02^800 ~ 7e6 over N_STEPS = 800 paper steps; the nonlinear loop saturates into a burst of
  ~1e4 N m (measured 3.8e4 A0 at step 61 in GS, 5.4e4 A0 at step 478 in Jacobi) that carries
  the state away from the set-point (it may fall back later to a smaller oscillation, hence the
  maximum over the run and not the end).
"""

import numpy as np
import pytest

from orchestrator import scenarios, stability as st
from orchestrator.master import CoSimulation, CoSimulationError
from plant import table1

GS, JAC = "gauss-seidel", "jacobi"
TAU = [f"actuator.tau{i}" for i in range(3)]
STATE = [f"plant.{n}" for n in ("q0", "q1", "q2", "xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi")]
STATE += [s.replace("plant.", "plant.d") for s in STATE]
# negligible dead zone, start 1e-3 rad off the set-point (module docstring)
NEAR_SET_POINT = [f"actuator.{b}{j}={s}1e-6" for j in (1, 2) for b, s in (("b_l", "-"), ("b_r", ""))]
NEAR_SET_POINT += [f"plant.q{i}_start={table1.Q_DESIRED[i] + 1e-3!r}" for i in range(3)]
N_STEPS = 800


_limits = {}


def limit(name, alg, overrides=None):
    key = (name, alg, tuple(overrides or ()))
    if key not in _limits:
        _limits[key] = st.stable_step(name, alg, overrides=overrides)
    return _limits[key]


def run(ssp_dir, name, alg, h, n_steps, overrides=(), record=TAU):
    spec = scenarios.load(name, ssp_dir).override(list(overrides))
    sim = CoSimulation(spec, h, n_steps * h, algorithm=alg, record=record, quiet=True)
    return sim, sim.run()


# ------------------------------------------------------------------------ the analysis itself
@pytest.mark.parametrize("name,alg", [("paper_wAFA", GS), ("paper_wAFA", JAC), ("practical_wAFA", GS)])
def test_bisection_brackets_the_crossing(name, alg):
    r = limit(name, alg)
    lo, hi = r["bracket"]
    assert r["step"] == lo
    assert r["rho_below"] < 1.0 < r["rho_above"]
    assert hi / lo <= 1 + 2e-3 + 1e-12          # stable_step's default rtol
    # recomputed from fresh components (the same function: this checks that the cached limit
    # carries no state between evaluations; the independent checks of the map are
    # test_sampled_eigenvalue_tends_to_one_plus_h_lambda and the slow co-simulations below)
    assert st.spectral_radius(name, lo, alg) == pytest.approx(r["rho_below"], abs=1e-12)
    assert st.spectral_radius(name, hi, alg) == pytest.approx(r["rho_above"], abs=1e-12)


def test_finite_differences_are_converged():
    # rho with the FD step halved: differences far below the margins 1 - rho that matter (>= 1e-7
    # for the W, mu leakage modes at these steps)
    for alg, h in ((GS, 5e-5), (JAC, 1.5e-5)):
        assert st.fd_check("paper_wAFA", h, alg) < 1e-9


def test_gauss_seidel_limit_is_the_euler_bound_of_the_fastest_pole():
    """The fastest continuous pole of the paper's loop is a real velocity mode (joint 2 and the
    cantilever's first mode, driven by the fast controller's delta'/eps feedback). Sampled with
    the chain evaluated at t_k and the torque held, it is integrated by forward Euler:
    mu = 1 + h lambda, stable for h < 2 / |lambda|. The bisected limit must agree to 0.5 %
    (bisection tolerance 0.2 %, plus the other modes' coupling, measured 0.13 %)."""
    lam = st.continuous_poles("paper_wAFA")
    fastest = lam[0]
    assert abs(fastest.imag) < 1e-6 * abs(fastest.real) and fastest.real < -1e4
    assert limit("paper_wAFA", GS)["step"] == pytest.approx(2 / abs(fastest.real), rel=5e-3)


def test_sampled_eigenvalue_tends_to_one_plus_h_lambda():
    """Two independent linearizations agree: the sampled map at h = 2 us has the eigenvalue
    1 + h lambda_fastest of the continuous loop (|h lambda| = 0.066; the O(h^2) coupling to the
    next modes, |lambda| <= 200 rad/s, is below 1e-4)."""
    comps = st.pure_components("paper_woAFA")
    lam = st.continuous_poles("paper_woAFA", comps=comps)[0].real
    h = 2e-6
    loop = st.SampledLoop(comps, h, GS)
    mu = np.linalg.eigvals(st.jacobian(loop.step, loop.equilibrium(), loop.scales()))
    assert np.min(mu.real) == pytest.approx(1 + h * lam, abs=1e-4)


@pytest.mark.parametrize("name,want", [("paper_wAFA", 250e-6), ("practical_wAFA", 17.5e-3)])
def test_fast_controller_step_limit_is_the_documented_one(name, want):
    """docs/hosts.md: the FastController's own limit is 250 us (the paper's continuous LQR) and
    17.5 ms (the practical discrete design); measured 249.6 us and 17.497 ms, within 0.5 % (the
    bisection's rtol is 1e-3, the docs round to 3 digits)."""
    assert st.pure_components(name).fast.largest_stable_step() == pytest.approx(want, rel=5e-3)


def test_paper_default_step_is_stable_for_gauss_seidel_not_jacobi():
    h = scenarios.PAPER_STEP
    assert st.spectral_radius("paper_wAFA", h, GS) < 1.0
    assert st.spectral_radius("paper_wAFA", h, JAC) > 1.0      # Jacobi needs < 17 us


def test_unknown_parameter_is_refused():
    """An override the FMUs do not have is refused, as `--set` refuses it (one parser)."""
    from orchestrator.system import SystemSpecError
    with pytest.raises(SystemSpecError, match="plant has no parameter 'nonsense'"):
        st.pure_components("paper_wAFA", ["plant.nonsense=1"])
    with pytest.raises(SystemSpecError, match="expected instance.variable=value"):
        st.pure_components("paper_wAFA", ["plant.l1"])


# ------------------------------------------------------- the map is the master's sequence
@pytest.mark.parametrize("alg", [GS, JAC])
@pytest.mark.parametrize("name,h", [("paper_wAFA", 1e-5), ("practical_woAFA", 1e-3)])
def test_map_replays_the_master(ssp_dir, name, alg, h):
    """The in-process map with the real dead zone, from the master's initial state, gives the
    co-simulation's plant trajectory (same code, same order: bitwise equal in practice; 1e-12
    allows for a different BLAS path)."""
    sim, r = run(ssp_dir, name, alg, h, 40, record=STATE)
    assert tuple(sim.order) == st.ORDER
    loop = st.SampledLoop(st.pure_components(name), h, alg, dead_zone=True)
    z = loop.initial_state()
    ys = [z[loop.slices["y"]]]
    for _ in range(40):
        z = loop.step(z)
        ys.append(z[loop.slices["y"]])
    assert np.max(np.abs(np.array(ys) - r.values)) <= 1e-12 * max(1.0, np.max(np.abs(r.values)))


# ---------------------------------------------------------- the limit against co-simulations
def _check_below(tau):
    a = np.max(np.abs(tau), axis=1)
    assert np.all(np.isfinite(a))
    assert a.max() <= 1.1 * a[0] and a[-len(a) // 10:].max() <= a[0], (a[0], a.max(), a[-len(a) // 10:].max())


def _check_above(run_it):
    try:
        _, r = run_it()
    except CoSimulationError as exc:
        assert "diverged" in str(exc)
        return
    a = np.max(np.abs(r.values), axis=1)
    assert a.max() >= 1e3 * a[0], (a[0], a.max())


@pytest.mark.slow
@pytest.mark.parametrize("alg", [GS, JAC])
def test_limit_against_cosimulation_paper(ssp_dir, alg):
    h_star = limit("paper_wAFA", alg, NEAR_SET_POINT)["step"]
    # just below: bounded, decaying; just above: diverges (module docstring)
    _, r = run(ssp_dir, "paper_wAFA", alg, 0.9 * h_star, N_STEPS, NEAR_SET_POINT)
    assert np.max(np.abs(r.values[0])) < 1.0     # the 1e-3 rad offset commands < 1 N m
    _check_below(r.values)
    _check_above(lambda: run(ssp_dir, "paper_wAFA", alg, 1.1 * h_star, N_STEPS, NEAR_SET_POINT))


def test_practical_scenario_stable_at_1ms_gauss_seidel(ssp_dir):
    h = scenarios.PRACTICAL_STEP
    assert limit("practical_wAFA", GS)["step"] > 2 * h          # measured 9.3 ms
    assert st.spectral_radius("practical_wAFA", h, GS) < 1.0
    # the shipped scenario as it runs (paper's initial state, +-5 N m dead zone), 1 s:
    # the initial transient commands ~120 N m; no chatter builds up and the vibrations decay
    _, r = run(ssp_dir, "practical_wAFA", GS, h, 1000, record=TAU + ["plant.xi1_1", "plant.xi2_1", "plant.chi"])
    tau, flex = r.values[:, :3], r.values[:, 3:]
    assert np.max(np.abs(tau)) < 200.0
    assert np.max(np.abs(flex[-100:])) < 0.5 * np.max(np.abs(flex[:500]))


@pytest.mark.slow
def test_practical_limit_against_cosimulation(ssp_dir):
    h_star = limit("practical_wAFA", GS, NEAR_SET_POINT)["step"]
    # 150 steps: rho(1.1 h*) = 1.22 gives a linear growth of 1e13 (measured: 3.4e4 A0 at step 139)
    _, r = run(ssp_dir, "practical_wAFA", GS, 0.9 * h_star, 150, NEAR_SET_POINT)
    _check_below(r.values)
    _check_above(lambda: run(ssp_dir, "practical_wAFA", GS, 1.1 * h_star, 150, NEAR_SET_POINT))
