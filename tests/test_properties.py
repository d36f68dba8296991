"""Property-based tests (hypothesis) on the pure models the FMUs wrap (issue 5).

Random valid inputs within physical bounds never crash and never return NaN (or inf); random
invalid parameters raise ParameterError whose message starts with the field's name. Example
counts are modest (the suite has to stay fast) and derandomized, so a run is reproducible;
`HYPOTHESIS_PROFILE=thorough` raises them for a longer exploration.

Physical bounds used for "valid" states: joint and base angles anywhere in [-pi, pi] (the
model is periodic), rates up to 5 rad/s, modal deflections up to 0.25 m (half the plant FMU's
small-deflection bound of 0.5 x link length on the 1 m link), base spring deflection up to
0.1 m, their rates up to 2 m/s, torques up to 200 N m (20x the paper's largest command).
"""
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from controllers.dead_zone import DeadZoneParameters, actuator_output, dead_zone
from controllers.dsc import SlowController, SlowControllerParameters
from controllers.fuzzy import FuzzyBasis
from controllers.lqr import FastController, FastControllerParameters
from controllers.reference import PROFILES, Reference, ReferenceParameters
from plant import SpaceRobotModel
from plant.parameters import ParameterError, PlantParameters

settings.register_profile("ci", max_examples=25, deadline=None, derandomize=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("thorough", max_examples=500, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

N_Q, N_FLEX = 3, 5
finite = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)
vec = lambda n, lo, hi: st.lists(finite(lo, hi), min_size=n, max_size=n).map(np.array)
angles = vec(N_Q, -math.pi, math.pi)
rates = vec(N_Q, -5.0, 5.0)
deflections = st.tuples(vec(4, -0.25, 0.25), finite(-0.1, 0.1)).map(lambda t: np.append(t[0], t[1]))
deflection_rates = vec(N_FLEX, -2.0, 2.0)
torques = vec(N_Q, -200.0, 200.0)
positive = lambda lo, hi: finite(lo, hi)
non_positive = st.one_of(st.just(0.0), finite(-1e6, -1e-12), st.just(-math.inf))
not_finite = st.sampled_from([math.nan, math.inf, -math.inf])

_MODEL = SpaceRobotModel()
_SLOW = {afa: SlowController(SlowControllerParameters(use_approximator=afa)) for afa in (True, False)}
_FAST = FastController()


def _all_finite(*arrays):
    return all(np.all(np.isfinite(np.asarray(a, float))) for a in arrays)


# ---------------------------------------------------------------- plant
@given(q=angles, delta=deflections, dq=rates, ddelta=deflection_rates, tau=torques)
def test_plant_mass_matrix_and_accelerations_for_random_states(q, delta, dq, ddelta, tau):
    """M(x) symmetric positive definite and finite; x'' finite; kinetic energy >= 0 and equal to
    1/2 v'M v; the two assemblies of M (feature tensors and Jacobian rows) agree."""
    x, v = np.concatenate([q, delta]), np.concatenate([dq, ddelta])
    M = _MODEL.mass_matrix(x)
    assert _all_finite(M)
    assert np.allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
    assert np.linalg.eigvalsh(M).min() > 0
    assert np.allclose(M, _MODEL.mass_matrix_rows(x), rtol=1e-10, atol=1e-10 * np.abs(M).max())
    a = _MODEL.accelerations(x, v, tau)
    assert _all_finite(a)
    T = _MODEL.kinetic_energy(x, v)
    assert T >= 0 and math.isclose(T, 0.5 * v @ M @ v, rel_tol=1e-12, abs_tol=1e-12)
    assert math.isfinite(_MODEL.energy(x, v)) and math.isfinite(_MODEL.angular_momentum(x, v))


@settings(max_examples=8)
@given(l0=positive(0.1, 2.0), lengths=st.tuples(positive(0.3, 3.0), positive(0.3, 3.0)),
       m0=positive(1.0, 2000.0), J0=positive(0.1, 1000.0), rho=st.tuples(positive(0.1, 10.0), positive(0.1, 10.0)),
       EI=st.tuples(positive(1.0, 500.0), positive(1.0, 500.0)), k_chi=positive(10.0, 1e5),
       hub_inertia=st.tuples(positive(0.0, 0.5), positive(0.0, 0.5)), q=angles, dq=rates, tau=torques)
def test_plant_random_valid_parameters(l0, lengths, m0, J0, rho, EI, k_chi, hub_inertia, q, dq, tau):
    """Any physically valid parameter set builds a model whose M is SPD and x'' finite at a
    random configuration (no deflection, so the small-deflection bound does not depend on the
    drawn lengths)."""
    model = SpaceRobotModel(PlantParameters(l0=l0, lengths=lengths, m0=m0, J0=J0, rho=rho, EI=EI, k_chi=k_chi,
                                            hub_inertia=hub_inertia))
    x = np.concatenate([q, np.zeros(N_FLEX)])
    v = np.concatenate([dq, np.zeros(N_FLEX)])
    assert np.linalg.eigvalsh(model.mass_matrix(x)).min() > 0
    assert _all_finite(model.accelerations(x, v, tau), model.natural_frequencies(x))


_PLANT_SCALARS = ["l0", "m0", "J0", "k_chi"]
_PLANT_PER_LINK = ["lengths", "rho", "EI"]


@given(field=st.sampled_from(_PLANT_SCALARS), value=st.one_of(non_positive, not_finite))
def test_plant_invalid_scalar_parameter_is_named(field, value):
    with pytest.raises(ParameterError) as info:
        PlantParameters(**{field: value})
    assert str(info.value).startswith(f"{field}="), str(info.value)


@given(field=st.sampled_from(_PLANT_PER_LINK + ["hub_mass", "hub_inertia"]), index=st.integers(0, 1),
       data=st.data())
def test_plant_invalid_per_link_parameter_is_named(field, index, data):
    """Lengths, densities, stiffnesses must be > 0; hub masses and inertias >= 0; the message
    names the field and the index (`lengths[1]=...`), or the field for a non-finite value."""
    bad = data.draw(finite(-1e6, -1e-12) if field.startswith("hub") else st.one_of(non_positive, not_finite))
    values = list(getattr(PlantParameters(), field))
    values[index] = bad
    with pytest.raises(ParameterError) as info:
        PlantParameters(**{field: tuple(values)})
    msg = str(info.value)
    assert msg.startswith(f"{field}[{index}]="), msg          # non-finite values too: the element is named
    assert (info.value.field, info.value.index) == (field, index)


# ---------------------------------------------------------------- dead zone
dz_params = st.builds(
    lambda bl, br, ml, mr, arr: DeadZoneParameters(b_l=bl, b_r=br, m_l=ml, m_r=mr, arrangement=arr),
    st.tuples(finite(-20, -1e-6), finite(-20, -1e-6)), st.tuples(finite(1e-6, 20), finite(1e-6, 20)),
    st.tuples(finite(0.01, 10), finite(0.01, 10)), st.tuples(finite(0.01, 10), finite(0.01, 10)),
    st.sampled_from(["slow_command", "joint_command"]))


@given(p=dz_params, a=vec(2, -1e4, 1e4), b=vec(2, -1e4, 1e4), tau_c=vec(3, -1e4, 1e4), tau_f=vec(3, -1e4, 1e4))
def test_dead_zone_random(p, a, b, tau_c, tau_f):
    """Finite; zero inside the band; the sign of the excess outside it; monotone
    non-decreasing; the base channel passes the sum through in both arrangements."""
    Da, Db = dead_zone(a, p), dead_zone(b, p)
    assert _all_finite(Da, Db)
    bl, br = np.array(p.b_l), np.array(p.b_r)
    inside = (a > bl) & (a < br)
    assert np.all(Da[inside] == 0)
    assert np.all(Da[a >= br] >= 0) and np.all(Da[a <= bl] <= 0)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    assert np.all(dead_zone(lo, p) <= dead_zone(hi, p))
    out = actuator_output(tau_c, tau_f, p)
    assert _all_finite(out) and out[0] == tau_c[0] + tau_f[0]


@given(field=st.sampled_from(["b_l", "b_r", "m_l", "m_r"]), index=st.integers(0, 1), data=st.data())
def test_dead_zone_invalid_parameter_is_named(field, index, data):
    """b_l >= 0, b_r <= 0, non-positive slopes, non-finite values: named with the index."""
    if field == "b_l":
        bad = data.draw(st.one_of(st.just(0.0), finite(1e-12, 1e6), not_finite))
    else:
        bad = data.draw(st.one_of(non_positive, not_finite))
    values = list(getattr(DeadZoneParameters(), field))
    values[index] = bad
    with pytest.raises(ParameterError) as info:
        DeadZoneParameters(**{field: tuple(values)})
    assert str(info.value).startswith(f"{field}[{index}]="), str(info.value)


# ---------------------------------------------------------------- fuzzy basis
@given(A=vec(12, -1e6, 1e6), gamma=st.integers(1, 9), width=finite(1e-2, 1e2), lo=finite(-10, 0), span=finite(0, 20))
def test_fuzzy_basis_is_a_partition_of_unity(A, gamma, width, lo, span):
    """O(A) >= 0, sums to one, finite, for inputs anywhere up to 1e6 (far from every centre the
    log-domain normalization keeps the nearest rules instead of 0/0)."""
    basis = FuzzyBasis(np.linspace(lo, lo + span, gamma), width, dim=12)
    O = basis(A)
    assert O.shape == (gamma,) and _all_finite(O)
    assert np.all(O >= 0) and math.isclose(O.sum(), 1.0, rel_tol=1e-12)


@given(width=st.one_of(non_positive, not_finite))
def test_fuzzy_invalid_width_is_named(width):
    with pytest.raises(ParameterError, match=r"^fuzzy_widths="):
        FuzzyBasis([0.0, 1.0], width, dim=4)


# ---------------------------------------------------------------- DSC slow controller
@given(afa=st.booleans(), q=angles, dq=rates, qd=angles, dqd=vec(3, -2.0, 2.0), h=finite(0.0, 0.1),
       w=finite(-50.0, 50.0), start=st.booleans())
def test_dsc_output_and_update_are_finite(afa, q, dq, qd, dqd, h, w, start):
    """From the initial state or a random one (weights and mu up to 50): tau_c finite, the
    update over any step in [0, 0.1] s finite, and h = 0 leaves the state unchanged."""
    ctrl = _SLOW[afa]
    x = ctrl.initial_state(q, dq, qd, dqd)
    if not start:
        x = x + w * np.sin(np.arange(x.size) + 1.0)
    tau = ctrl.output(x, q, dq, qd, dqd)
    x1 = ctrl.update(x, q, dq, qd, dqd, h)
    assert tau.shape == (N_Q,) and _all_finite(tau, x1)
    assert np.allclose(ctrl.update(x, q, dq, qd, dqd, 0.0), x, rtol=0, atol=1e-12 * (1 + np.abs(x).max()))


@given(field=st.sampled_from(["c1", "c2", "eta2", "beta1", "beta2", "lambda1", "lambda2"]),
       value=st.one_of(non_positive, not_finite))
def test_dsc_invalid_gain_is_named(field, value):
    with pytest.raises(ParameterError) as info:
        SlowControllerParameters(**{field: value})
    assert str(info.value).startswith(f"{field}="), str(info.value)


@given(n=st.one_of(st.integers(-5, 0), st.sampled_from([1.5, True, "3"])))
def test_dsc_invalid_rule_count_is_named(n):
    with pytest.raises(ParameterError, match=r"^n_rules="):
        SlowControllerParameters(n_rules=n)


# ---------------------------------------------------------------- LQR fast controller
@given(q=angles, dq=rates, delta=deflections, ddelta=deflection_rates, tau_c=torques)
def test_lqr_output_is_finite(q, dq, delta, ddelta, tau_c):
    """tau_f = -K P with z_bar of Eq. 14 at any configuration: finite; linear in the fast
    state at fixed (q, q', tau_c), so doubling (delta, delta') around the slow manifold
    changes tau_f by exactly the same amount again (up to rounding)."""
    f0 = _FAST.output(q, dq, np.zeros(N_FLEX), np.zeros(N_FLEX), tau_c)
    f1 = _FAST.output(q, dq, delta, ddelta, tau_c)
    f2 = _FAST.output(q, dq, 2 * delta, 2 * ddelta, tau_c)
    assert _all_finite(f0, f1, f2)
    scale = 1e-9 * (1 + np.abs(f0).max() + np.abs(f1).max())
    assert np.allclose(f2 - f1, f1 - f0, rtol=0, atol=scale)


@settings(max_examples=6)
@given(Q=finite(1e-3, 1e3), R=finite(1e-3, 1e3), q=angles, design=st.sampled_from(["continuous", "discrete"]),
       Ts=finite(1e-4, 5e-3))
def test_lqr_design_for_random_weights_is_finite(Q, R, q, design, Ts):
    ctrl = FastController(FastControllerParameters(Q=Q, R=R, design=design, sample_period=Ts), q_design=q)
    assert _all_finite(ctrl.K)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")     # nan * eye
@given(field=st.sampled_from(["Q", "R"]), value=st.one_of(finite(-1e6, -1e-6), not_finite, st.just(0.0)))
def test_lqr_invalid_weight_is_named(field, value):
    """Q must be positive semi-definite (so Q = 0 is valid), R positive definite."""
    assume(not (field == "Q" and value == 0.0))
    with pytest.raises(ParameterError) as info:
        FastControllerParameters(**{field: value})
    assert str(info.value).startswith(f"{field}"), str(info.value)


@given(matrix=st.sampled_from(["Q", "R"]), data=st.data())
def test_lqr_matrix_weight_not_definite_is_named(matrix, data):
    """A full matrix with one negative eigenvalue (or, for R, a zero one), symmetric."""
    n = 10 if matrix == "Q" else 3
    ev = np.array(data.draw(vec(n, 0.1, 10.0)))
    ev[data.draw(st.integers(0, n - 1))] = data.draw(finite(-10.0, -1e-3) if matrix == "Q" else finite(-10.0, 0.0))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    U, _ = np.linalg.qr(rng.normal(size=(n, n)))
    M = U @ np.diag(ev) @ U.T
    M = 0.5 * (M + M.T)
    with pytest.raises(ParameterError, match=rf"^{matrix}: must be positive (semi-)?definite"):
        FastControllerParameters(**{matrix: M})


@given(field=st.sampled_from(["sample_period", "reschedule_interval"]), value=st.one_of(finite(-1e3, -1e-9), not_finite))
def test_lqr_invalid_period_is_named(field, value):
    with pytest.raises(ParameterError, match=rf"^{field}="):
        FastControllerParameters(**{field: value})


# ---------------------------------------------------------------- reference
@given(qd=angles, q0=angles, duration=finite(1e-3, 100.0), t=finite(-10.0, 200.0), profile=st.sampled_from(PROFILES))
def test_reference_is_finite_and_ends_at_the_set_point(qd, q0, duration, t, profile):
    ref = Reference(ReferenceParameters(q_desired=tuple(qd), q_start=tuple(q0), profile=profile, duration=duration))
    pos, vel, acc = ref.at(t)
    assert _all_finite(pos, vel, acc)
    ulps = 4 * np.finfo(float).eps * (np.abs(q0) + np.abs(qd))     # q0 + (qd - q0) * 1 is qd to rounding
    if profile == "constant" or t >= duration:
        assert np.all(np.abs(pos - qd) <= ulps) and np.all(vel == 0) and np.all(acc == 0)
    elif t <= 0:
        assert np.array_equal(pos, q0) and np.all(vel == 0)
    else:          # between the two ends of the quintic, component by component
        assert np.all(pos >= np.minimum(q0, qd) - 1e-12) and np.all(pos <= np.maximum(q0, qd) + 1e-12)


@given(field=st.sampled_from(["q_desired", "q_start", "duration"]), bad=st.one_of(not_finite, non_positive))
def test_reference_invalid_parameter_is_named(field, bad):
    assume(field == "duration" or not math.isfinite(bad))
    value = bad if field == "duration" else (0.0, bad, 0.0)
    with pytest.raises(ParameterError) as info:
        ReferenceParameters(**{field: value})
    assert str(info.value).startswith(f"{field}=" if field == "duration" else f"{field}[1]="), str(info.value)
    assert info.value.field == field and info.value.index == (None if field == "duration" else 1)
