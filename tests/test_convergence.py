"""The co-simulation (built FMUs, Gauss-Seidel master) converges to the monolithic continuous-time
closed loop (orchestrator/monolithic.py: same plant, controller and actuator code, controller
evaluated continuously) as the communication step shrinks.

Set-up. Horizon T = 0.2 s from the paper's initial state: it holds the whole fast transient
(the initial torque step, the B2 mode-1 peak near 0.06 s, the first B1 peak near 0.3 s) and ends
long before the dead-zone hunting makes trajectories sensitive to rounding (docs/chosen_values.md,
finding 5). Both sides are compared every 1 ms (the co-simulation decimated, the monolithic
solution at t_eval); the error is max |q_cosim - q_mono| over that grid (rad), and the same for
the deflections [xi; chi] (m). The monolithic reference is Radau with rtol 1e-9, atol 1e-11:
measured 9e-13 from an rtol 1e-11 run, seven orders below the smallest error compared here.

Order. The master holds every torque over a step (zero-order hold of the controllers, Eqs. 34
and 57 evaluated at t_k only), a first-order approximation of the continuous loop: the error is
C h + O(h^2). The order is measured where the loop is smooth: DSC-woAFA with a negligible dead
zone (+-1e-9 N m, the actuator then is the identity to 1e-9 N m), at 40, 20 and 10 us, i.e.
h |lambda_max| = 1.3, 0.66, 0.33 against the fastest closed-loop pole -3.28e4 rad/s
(orchestrator/stability.py; stable limit 61 us). Measured: errors 4.41e-5, 2.21e-5, 1.11e-5 rad,
orders 1.00 and 1.00.

Bound. The default case (DSC-wAFA, joint_command dead zone of +-5 N m) at the default step
5e-5 s: measured 7.6e-5 rad and 4.3e-5 m over [0, 0.2] s. The dead zone adds an O(h) local
error at each band crossing, and 50 us is close to the stable limit (h |lambda_max| = 1.64: the
fastest mode rings with factor -0.64 per step), so the order there is irregular (1.5 between 50
and 25 us, 1.0 between 25 and 12.5 us); the bound asserted is twice the measured error.
"""
import numpy as np
import pytest

from controllers.dead_zone import DeadZoneParameters
from controllers.dsc import SlowControllerParameters
from orchestrator import scenarios
from orchestrator.master import CoSimulation
from orchestrator.monolithic import MonolithicConfig, simulate

T = 0.2
GRID = 1e-3
COORDS = ["q0", "q1", "q2"]
FLEX = ["xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi"]
RECORD = [f"plant.{n}" for n in COORDS + FLEX]
TINY = 1e-9
TINY_OVERRIDES = [f"actuator.{b}{j}={s}{TINY!r}" for j in (1, 2) for b, s in (("b_l", "-"), ("b_r", ""))]
ORDER_STEPS = (4e-5, 2e-5, 1e-5)
BOUND_Q, BOUND_DELTA = 1.5e-4, 1e-4       # rad, m at the default step (2 x measured, docstring)


def monolithic(use_approximator, dead_zone):
    cfg = MonolithicConfig(slow=SlowControllerParameters(use_approximator=use_approximator), dead_zone=dead_zone,
                           t_end=T, method="Radau", rtol=1e-9, atol=1e-11, max_step=1e-3, output_interval=GRID)
    r = simulate(cfg)
    assert r.success, r.message
    return r


def cosim_errors(ssp_dir, name, h, mono, overrides=()):
    spec = scenarios.load(name, ssp_dir).override(list(overrides))
    dec = int(round(GRID / h))
    r = CoSimulation(spec, h, T, record=RECORD, decimation=dec, quiet=True).run()
    assert np.allclose(r.time, mono.t, atol=1e-12)
    x = r.values
    return float(np.max(np.abs(x[:, :3] - mono.x[:, :3]))), float(np.max(np.abs(x[:, 3:] - mono.x[:, 3:])))


@pytest.mark.slow
def test_first_order_convergence_smooth_loop(ssp_dir):
    mono = monolithic(False, DeadZoneParameters(b_l=(-TINY,) * 2, b_r=(TINY,) * 2))
    errs = [cosim_errors(ssp_dir, "paper_woAFA", h, mono, TINY_OVERRIDES) for h in ORDER_STEPS]
    eq = np.array([e[0] for e in errs])
    ed = np.array([e[1] for e in errs])
    print("\nh (s), max|dq| (rad), max|d delta| (m):", [(h, *e) for h, e in zip(ORDER_STEPS, errs)])
    orders_q = np.log2(eq[:-1] / eq[1:])
    orders_d = np.log2(ed[:-1] / ed[1:])
    # ZOH: error C h + O(h^2); the O(h^2) part is < 1 % at these steps (measured orders 1.00):
    # +-0.1 would catch an order-2 error (a hold the master does not have) or an order-0 one
    # (an extra delay or a wrong sequencing, which leaves an O(1)-in-h offset).
    assert np.all(np.abs(orders_q - 1.0) < 0.1), orders_q
    assert np.all(np.abs(orders_d - 1.0) < 0.1), orders_d
    # the constant: C = e / h ~ 1.1 rad/s over 0.2 s; the error at 10 us is ~1e-5 rad
    assert eq[-1] < 2e-5


@pytest.mark.slow
def test_default_case_within_bound_and_shrinking(ssp_dir):
    mono = monolithic(True, DeadZoneParameters())
    h0 = scenarios.PAPER_STEP
    eq0, ed0 = cosim_errors(ssp_dir, "paper_wAFA", h0, mono)
    print(f"\ndefault step {h0}: max|dq| {eq0:.3e} rad, max|d delta| {ed0:.3e} m")
    assert eq0 < BOUND_Q and ed0 < BOUND_DELTA
    eq1, ed1 = cosim_errors(ssp_dir, "paper_wAFA", h0 / 2, mono)
    # halving the step at least halves... roughly: measured factor 2.9 (q) and 2.9 (delta);
    # asserted > 1.5, i.e. the co-simulation approaches the monolithic loop with the dead zone too
    assert eq0 / eq1 > 1.5 and ed0 / ed1 > 1.5, (eq0, eq1, ed0, ed1)
