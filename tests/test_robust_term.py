"""The robust anti-dead-zone term of the SlowController (controllers/dsc.py; ours, NOT the
paper's): tau_c,j -= robust_gain tanh(sigma_j / robust_width), sigma = c1 s1 - robust_rate_weight
v2d' / c1, on the joints, off by default.

Off, the controller is the paper's Eq. 34 exactly (bitwise: the committed reference data of the
paper scenarios, tests/test_reference_data.py, do not change). On:
- numpy: the output is the off output minus the term, to 1e-12 of |tau_c| (one subtraction
  more, the same tanh), and the base channel, which has no dead zone, is bitwise unchanged;
- the compiled kernel (controllers/kernel.c) against numpy: 1e-12 relative, as
  tests/test_kernels.py holds every kernel (libm's tanh and numpy's differ by at most an ulp;
  the inputs put sigma inside the boundary layer, where the slope k_r/eps is largest);
- the pythonfmu FMU on both kernel paths against the pure controller: 1e-12 (as
  tests/test_controller_fmus.py);
- the monolithic practical_wAFA_robust loop (slow): joints over [18, 20] s within 5e-4 rad
  (issue 21's goal) and the base no worse than practical_wAFA's (5.0e-3 rad measured; the bound
  allows 10 %);
- the sampled loop (orchestrator/stability.py): both robust scenarios stable at their shipped
  step with the master's Gauss-Seidel, the limits docs/stability.md gives.
"""
import math

import numpy as np
import pytest

from controllers import chosen_values as cv
from controllers import compiled as cc
from controllers.dead_zone import DeadZoneParameters
from controllers.dsc import SlowController, SlowControllerParameters, slow_table
from orchestrator import scenarios
from plant import table1
from plant.fmu_parameters import ParameterError

from .fmu_runner import open_fmu
from .test_native_controller_fmus import built  # noqa: F401  (its fixture: the pythonfmu and native SlowController)

ON = SlowControllerParameters(robust_term=True)


def _sigma(p, state, q, qd, dqd):
    """The term's surface, written out: c1 s1 - lambda_r v2d' / c1, v2d' = (v2~ - v2d) / eta2."""
    s1 = q - qd
    return p.c1 * s1 - p.robust_rate_weight * ((dqd - p.c1 * s1) - state[:3]) / p.eta2 / p.c1


def _inputs(rng, ctrl, n=200):
    """States and inputs with sigma within a few boundary-layer widths (both of its parts)."""
    p = ctrl.params
    eps = p.robust_width
    for _ in range(n):
        state = rng.normal(size=ctrl.n_state)
        qd, dqd = np.array(table1.Q_DESIRED), 0.1 * rng.normal(size=3)
        q = qd + 2 * eps / p.c1 * rng.normal(size=3)
        state[:3] = (dqd - p.c1 * (q - qd)) + 2 * eps * p.c1 * p.eta2 / p.robust_rate_weight * rng.normal(size=3)
        dq = state[:3] + rng.normal(size=3)
        yield state, q, dq, qd, dqd


def test_off_by_default_and_labelled_as_ours():
    assert SlowControllerParameters().robust_term is False
    rows = {e.name: e for e in slow_table(table1.MODES)}
    assert rows["robust_term"].start is False and "NOT IN THE PAPER" in rows["robust_term"].description
    assert rows["robust_gain"].start == cv.ROBUST_GAIN and rows["robust_width"].start == cv.ROBUST_WIDTH
    assert rows["robust_rate_weight"].start == cv.ROBUST_RATE_WEIGHT
    practical = scenarios.SCENARIOS["practical_wAFA_robust"].parameters["slow_controller"]
    assert {k: practical[k] for k in cv.ROBUST_PRACTICAL} == cv.ROBUST_PRACTICAL
    on = {n for n, sc in scenarios.SCENARIOS.items() if sc.parameters.get("slow_controller", {}).get("robust_term")}
    assert on == {"paper_wAFA_robust", "practical_wAFA_robust"}
    for name in on:
        assert "not in the paper" in scenarios.SCENARIOS[name].description


def test_default_gain_bounds_the_dead_zones_remainder():
    """D(v) = m v + d(v), |d| <= m max(b_r, -b_l) (Wang et al. 2004), and the term acts on the
    command, before the slope: k_r above |d| / m = the widest band in command units for the dead
    zone every shipped scenario binds (the default one: no scenario sets actuator.*); with a
    slope below 1 a bound of m b would not be (robust_bound is not m b)."""
    assert not any("actuator" in sc.parameters for sc in scenarios.SCENARIOS.values())
    dz = DeadZoneParameters()
    bound = max(max(-b for b in dz.b_l), max(dz.b_r))
    assert cv.ROBUST_GAIN == pytest.approx(cv.ROBUST_MARGIN * bound, rel=1e-15) and cv.ROBUST_MARGIN > 1
    assert cv.robust_bound([12.4, 3.0], [-8.4, -4.0]) == 12.4      # fidelity sample 99: m_r1 0.81 x 12.4 = 10.1


def test_term_is_minus_gain_tanh_on_the_joints_only():
    off, on = SlowController(SlowControllerParameters()), SlowController(ON)
    k, eps = ON.robust_gain, ON.robust_width
    inside = 0
    for state, q, dq, qd, dqd in _inputs(np.random.default_rng(1), on):
        a, b = off.output(state, q, dq, qd, dqd), on.output(state, q, dq, qd, dqd)
        sigma = _sigma(ON, state, q, qd, dqd)
        inside += int(np.sum(np.abs(sigma[1:]) < eps))
        assert a[0] == b[0]                                       # the base: no dead zone, no term
        np.testing.assert_allclose(b[1:] - a[1:], -k * np.tanh(sigma[1:] / eps), rtol=0, atol=1e-12 * np.abs(a).max())
        # no velocity in sigma: the term does not change with q' (the sampled loop's reason)
        np.testing.assert_allclose(on.output(state, q, dq + 1.0, qd, dqd)[1:] - off.output(state, q, dq + 1.0, qd, dqd)[1:],
                                   b[1:] - a[1:], rtol=0, atol=1e-12 * np.abs(a).max())
        # the state's evolution does not depend on the term (it has no state)
        assert np.array_equal(off.update(state, q, dq, qd, dqd, 1e-3), on.update(state, q, dq, qd, dqd, 1e-3))
    assert inside > 50                                            # the inputs do probe the layer


CTRL_LIB, CTRL_WHY = cc.library()


@pytest.mark.skipif(CTRL_LIB is None, reason=f"no compiled kernels here: {CTRL_WHY}")
@pytest.mark.parametrize("use_approximator", [True, False])
def test_kernel_matches_numpy_in_the_boundary_layer(use_approximator):
    ctrl = SlowController(SlowControllerParameters(use_approximator=use_approximator, robust_term=True,
                                                   robust_gain=7.0, robust_width=0.01, robust_rate_weight=0.4))
    kernel = cc.CompiledSlowController(ctrl, CTRL_LIB)
    worst, out = 0.0, np.empty(3)
    for state, q, dq, qd, dqd in _inputs(np.random.default_rng(2), ctrl):
        kernel.output(state, np.concatenate([q, dq, qd, dqd]), out)
        want = ctrl.output(state, q, dq, qd, dqd)
        worst = max(worst, float(np.max(np.abs(out - want)) / np.max(np.abs(want))))
    assert worst < 1e-12, worst


@pytest.mark.parametrize("field, value, message", [
    ("robust_gain", 0.0, "robust_gain=0.0: must be finite and > 0"),
    ("robust_gain", -5.5, "robust_gain=-5.5: must be finite and > 0"),
    ("robust_width", 0.0, "robust_width=0.0: must be finite and > 0"),
    ("robust_width", math.inf, "robust_width=inf: must be finite and > 0"),
    ("robust_rate_weight", 0.0, "robust_rate_weight=0.0: must be finite and > 0"),
    ("robust_rate_weight", math.nan, "robust_rate_weight=nan: must be finite and > 0"),
])
def test_invalid_parameters_are_refused_with_their_name(field, value, message):
    with pytest.raises(ParameterError) as info:
        SlowControllerParameters(**{field: value})
    assert str(info.value) == message


@pytest.mark.parametrize("compiled", [False, True])
def test_fmu_matches_the_pure_controller(fmu_dir, compiled):
    """The pythonfmu SlowController with robust_term on, inputs held over each step (as
    tests/test_controller_fmus.py): its outputs equal the pure controller's to 1e-12."""
    p = SlowControllerParameters(robust_term=True, robust_gain=6.0, robust_width=0.005, robust_rate_weight=0.3)
    ctrl = SlowController(p)
    rng = np.random.default_rng(3)
    names = [f"{x}{i}" for x in ("q", "dq", "qd", "dqd") for i in range(3)]
    with open_fmu(fmu_dir / "SlowController.fmu", parameters={"robust_term": True, "robust_gain": 6.0,
                                                              "robust_width": 0.005, "robust_rate_weight": 0.3,
                                                              "compiled_kernels": compiled}) as (s, vr):
        state, h = None, 1e-3
        for k in range(30):
            q = np.array(table1.Q_DESIRED) + 0.01 * rng.normal(size=3)
            qd, dqd = np.array(table1.Q_DESIRED), np.zeros(3)
            dq = (state[:3] if state is not None else -p.c1 * (q - qd)) + 0.01 * rng.normal(size=3)
            s.setReal([vr[n] for n in names], [float(v) for v in np.concatenate([q, dq, qd, dqd])])
            if state is None:
                state = ctrl.initial_state(q, dq, qd, dqd)
            got = np.array(s.getReal([vr[f"tau_c{i}"] for i in range(3)]))
            want = ctrl.output(state, q, dq, qd, dqd)
            assert np.allclose(got, want, rtol=1e-12, atol=1e-12), (k, got, want)
            s.doStep(k * h, h)
            state = ctrl.update(state, q, dq, qd, dqd, h)


@pytest.mark.slow
def test_practical_robust_reaches_the_goal_monolithic():
    """20 s of the continuous practical_wAFA_robust loop (~20 s wall): joints within 5e-4 rad
    over [18, 20] s, the base within 1.1 x practical_wAFA's 5.0e-3 rad (docs/fidelity.md)."""
    from orchestrator.monolithic import MonolithicConfig, simulate
    r = simulate(MonolithicConfig.from_scenario("practical_wAFA_robust"))
    assert r.success, r.message
    e = r.max_abs_error(*table1.SCORE_WINDOW)
    assert e[1] <= 5e-4 and e[2] <= 5e-4 and e[0] <= 1.1 * 5.0e-3, e


def test_reversals_per_second_counts_sign_changes_in_the_window():
    """orchestrator/metrics.py: sign changes per second over the window, exact zeros (a torque
    inside the dead band) skipped; a 5 Hz square wave sampled every 1 ms has 10 per second."""
    from orchestrator.metrics import trajectory_metrics
    t = np.arange(0, 20001) * 1e-3
    square = np.where(np.floor(t * 10 + 0.5) % 2 == 0, 1.0, -1.0)
    banded = np.where(np.abs(square) > 0, square, 0.0) * (t % 0.2 > 0.05)    # zeros between the pulses
    m = trajectory_metrics(t, (18.0, 20.0), [None] * 3, {}, {"tau": [square, banded, np.zeros_like(t)]})
    rev = m["torque"]["tau"]["reversals_per_s"]
    assert rev[0] == pytest.approx(10.0, abs=0.5) and rev[1] == pytest.approx(10.0, abs=0.5) and rev[2] == 0.0


def test_report_puts_the_three_variants_side_by_side(tmp_path, monkeypatch):
    from orchestrator import plots
    from orchestrator.report import ALL_VARIANTS, write_report
    from .test_report import expected_emax, synthetic
    monkeypatch.setattr(plots, "all_figures", lambda *a, **k: [])      # the tables only (figures: test_report)
    assert ALL_VARIANTS == ("wAFA", "woAFA", "wAFA_robust")
    res = {"wAFA": synthetic((1e-3, 1e-2, 1e-2)), "woAFA": synthetic((1e-4, 2.6e-2, 1.3e-2)),
           "wAFA_robust": synthetic((1e-3, 2e-4, 6e-5))}
    text = write_report(res, tmp_path, {"errors": {}}).read_text()
    section = text.split("## The three slow controllers side by side")[1].split("\n## ")[0]
    assert "ours, not the paper's" in section
    rows = [line for line in section.splitlines() if line.startswith("| DSC-")]
    assert [r.split(" |")[0] for r in rows] == ["| DSC-wAFA", "| DSC-woAFA", "| DSC-wAFA_robust"]
    assert f"{expected_emax(2e-4):.2e} / " in rows[2]          # joint 1's peak error of the robust run
    # without the robust run (the paper's pair only) the section is not there
    text = write_report({k: res[k] for k in ("wAFA", "woAFA")}, tmp_path / "two", {"errors": {}}).read_text()
    assert "side by side" not in text


def test_the_shipped_steps_stay_stable_with_the_term():
    """orchestrator/stability.py (the dead zone replaced by its slope), Gauss-Seidel as the master
    runs: the term's slope is a stiffness, not a velocity gain, and the shipped steps stay inside
    the limits (docs/stability.md: paper 60.9 us > 50 us, as without the term; practical 1.38 ms
    > 1 ms); just beyond them the loop is unstable (the bracket, 15 % either side). The
    continuous loops stay stable (poles in the left half-plane). The s2 form of the term (slope
    k_r / eps = 2750 N m s/rad on q') was stable below 1 us and 33 us only."""
    from orchestrator import stability
    rho = stability.spectral_radius
    for name, limit in (("paper_wAFA_robust", 6.09e-5), ("practical_wAFA_robust", 1.384e-3)):
        comps = stability.pure_components(name)
        assert rho(name, scenarios.SCENARIOS[name].step, comps=comps) < 1, name
        assert rho(name, 0.85 * limit, comps=comps) < 1 < rho(name, 1.15 * limit, comps=comps), name
        assert np.max(np.real(stability.continuous_poles(name, comps=comps))) < 0, name


@pytest.mark.fmu
def test_native_fmu_matches_the_pythonfmu_one_with_the_term(built):
    """The native SlowController (fmus/native/models/slow_controller.c, the same kernel.c) against
    the pythonfmu one on tests/test_native_controller_fmus.py's recorded loop, the term on with a
    wide layer (eps = 0.5 rad/s keeps sigma inside it on that loop): as close as that file holds
    the term-off controller (its TOLERANCE), and the term does change the outputs."""
    from .test_native_controller_fmus import TOLERANCE, run
    on = {"robust_term": True, "robust_gain": 6.0, "robust_width": 0.5, "robust_rate_weight": 0.3}
    a, ma = run(built[1], on)
    b, mb = run(built[0], on)
    off, _ = run(built[0], {k: v for k, v in on.items() if k != "robust_term"})
    assert ma == mb == [] and a.shape == b.shape
    scale = np.ptp(b, axis=0)
    assert np.max(np.abs(a - b) / scale) <= TOLERANCE
    assert np.max(np.abs(b[:, 1:] - off[:, 1:])) > 0.1 and np.array_equal(b[:, 0], off[:, 0])
