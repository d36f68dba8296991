"""fmus/native/eigen.c and fmus/native/plant_checks.c (the plant's remaining set-up and its
parameter checks in C) against the Python models: scipy's eigh, PlantIntegrator (omega_max,
h_max, the substep count), plant/setup.py plant_build (the bounds, the MAX_SUBSTEP_RATE
refusal) and the parameter messages of docs/robustness.md (tests/test_robustness.py
INVALID_ROWS: the same strings the pythonfmu FMUs are held to) and of PlantParameters.

Tolerances and why:
- messages, names, repr, bounds, substep counts: exactly (strings; the bounds are one product);
- eigenvalues of K v = lambda M v: 1e-12 of the largest. Both reduce by the Cholesky factor of M
  (scipy's dsygvd, then a tridiagonal solver; here cyclic Jacobi), and the reduction's rounding
  is amplified by M's conditioning (cond(M) up to 1e5 in the three-link plant): measured at most
  1.1e-13 there (numpy's eigvalsh on this file's reduced matrix agrees with the Jacobi values to
  1e-15, so the difference is the reduction, and a third reduction, eig of K^1/2 M^-1 K^1/2, is
  as far from either: 1.2e-13); 9.9e-14 in the paper's plant (20 random configurations each);
- omega_max from the native chain (plant_setup.c's tensors, plant/kernel.c's M(x_ref), eigen.c)
  against PlantIntegrator's (the numpy model's M, scipy's eigh): 1e-12 relative, for the same
  reason (the square root halves the eigenvalue's relative difference): measured 8.6e-14.
"""
import math

import numpy as np
import pytest
from scipy.linalg import eigh

from controllers.dsc import slow_table
from controllers.lqr import fast_table
from plant.fmu_parameters import ParameterError
from plant.integrator import MAX_SUBSTEPS, PlantIntegrator
from plant.model import SpaceRobotModel
from plant.parameters import PlantParameters
from plant.setup import PlantSetup, build_plant, plant_build, plant_fmu_table

from . import native_loader as nl
from .test_kernels import PLANTS
from .test_robustness import _PLANT_ROWS, INVALID_ROWS, _expand

try:
    nl.library()
except Exception as exc:
    pytest.skip(f"native sources not compiled here: {exc}", allow_module_level=True)

MODES = (2, 2)
STRUCTURES = [(2, 2), (1,), (3, 0, 2), (0, 0)]


def test_repr_and_g_format_are_pythons():
    rng = np.random.default_rng(7)
    bits = rng.integers(0, 2 ** 63, 3000, dtype=np.uint64)
    values = list(bits.view(np.float64)) + list(-bits[:500].view(np.float64))
    values += list(rng.uniform(-2, 2, 500)) + list(10.0 ** rng.uniform(-30, 30, 500))
    values += [0.0, -0.0, 1.0, -1.0, 0.5, -0.1, 1.5, 1e-4, 1e-5, 9.999e-5, 1e15, 1e16, 1234567890123456.0,
               12345678901234567.0, 1e300, 1e-300, 5e-324, 1.7976931348623157e308, 1e12, 1e-12, 1e+13, 0.035,
               math.nan, -math.nan, math.inf, -math.inf, 2.0 ** 31, 1 / 3]
    bad = [(v, nl.py_repr(v), repr(float(v))) for v in values if nl.py_repr(v) != repr(float(v))]
    assert not bad, bad[:5]
    for prec in (3, 4, 6):
        bad = [(v, prec) for v in values if nl.py_g(v, prec) != format(float(v), f".{prec}g")]
        assert not bad, bad[:5]


@pytest.mark.parametrize("modes", STRUCTURES)
def test_names_are_the_fmu_tables(modes):
    assert nl.plant_fmu_names(modes) == [e.name for e in plant_fmu_table(modes) if e.kind == "real"]


@pytest.mark.parametrize("name", list(PLANTS))
def test_generalized_eigenvalues_match_scipy(name):
    model = SpaceRobotModel(PLANTS[name])
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(20):
        x = np.zeros(model.layout.n)
        x[:model.layout.n_q] = rng.uniform(-np.pi, np.pi, model.layout.n_q)
        M = model.mass_matrix(x)
        code, lam = nl.gen_eigvals(model.K, M)
        assert code == 0
        ref = eigh(model.K, M, eigvals_only=True)
        worst = max(worst, float(np.max(np.abs(lam - ref)) / np.max(np.abs(ref))))
    assert worst < 1e-12, worst


def test_symmetric_eigenvalues_and_refusals():
    rng = np.random.default_rng(5)
    for n in (1, 2, 5, 12):
        A = rng.normal(size=(n, n))
        A = A + A.T
        code, lam = nl.sym_eigvals(A)
        assert code == 0
        ref = np.linalg.eigvalsh(A)
        assert np.max(np.abs(lam - ref)) <= 1e-13 * np.max(np.abs(ref))
    code, lam = nl.sym_eigvals(np.diag([3.0, -1.0, 2.0]))        # already diagonal: sorted
    assert code == 0 and lam.tolist() == [-1.0, 2.0, 3.0]
    assert nl.gen_eigvals(np.eye(2), np.diag([1.0, -1.0]))[0] == 2          # M not positive definite
    assert nl.gen_eigvals(np.eye(2), np.diag([1.0, math.nan]))[0] == 1      # not finite
    assert nl.sym_eigvals(np.array([[math.inf]]))[0] == 1


@pytest.mark.parametrize("name", list(PLANTS))
def test_omega_max_substeps_and_bounds_from_the_native_chain(name):
    params = PLANTS[name]
    x0 = np.random.default_rng(2).uniform(-1, 1, SpaceRobotModel(params).layout.n)
    setup = PlantSetup(x0=tuple(x0), v0=(0.0,) * len(x0), deflection_limit=0.3)
    built = plant_build(params, setup, compiled=False)
    lay = built.model.layout
    native = nl.plant_setup(params)
    x_ref = np.where(np.arange(lay.n) < lay.n_q, x0, 0.0)
    M = nl.mass_matrix(native, x_ref)
    code, omega = nl.omega_max(M, native["k_diag"])
    assert code == 0
    assert abs(omega - built.integrator.omega_max) <= 1e-12 * built.integrator.omega_max
    h_max = setup.substep_fraction / omega
    for h in (1e-6, 2e-5, 5e-5, 1e-4, 1e-3, 0.01, 1.0, 100.0):
        code, n, _ = nl.substeps(h, h_max)
        assert code == 0 and n == built.integrator.substeps(h), h
    code, db, sb = nl.plant_bounds(params.modes, setup.deflection_limit, params.l0, params.lengths)
    assert code == 0
    assert db.tolist() == built.deflection_bound.tolist() and sb.tolist() == built.state_bound.tolist()


def test_a_rigid_model_runs_at_one_radian_per_second():
    """No modes and chi rigid in the limit: omega_max = FREQUENCY_MARGIN x 1 (PlantIntegrator)."""
    params = PlantParameters.for_structure((0,), k_chi=1e-12)
    integ = PlantIntegrator(SpaceRobotModel(params), compiled=False)
    native = nl.plant_setup(params)
    code, omega = nl.omega_max(nl.mass_matrix(native, np.zeros(3)), native["k_diag"])
    assert code == 0 and omega == integ.omega_max == 1.25


def test_substep_refusal_message_is_the_integrators():
    integ = PlantIntegrator(SpaceRobotModel(PlantParameters()), compiled=False)
    for h in (1e6, 3.3e5, 1e300):
        with pytest.raises(ValueError) as exc:
            integ.substeps(h)
        code, n, msg = nl.substeps(h, integ.h_max)
        assert code == 1 and n == -7 and msg == str(exc.value)
    h = MAX_SUBSTEPS * integ.h_max * (1 - 1e-12)       # just inside: the largest count accepted
    assert nl.substeps(h, integ.h_max)[:2] == (0, integ.substeps(h))


def _python_message(values: dict, modes=MODES) -> str:
    """The plant FMU's refusal of `values`, from the Python models alone (build_plant and the
    table's fmu_message; no FMU), or '' if accepted."""
    table = plant_fmu_table(modes)
    full = table.complete(values)
    for e in table:          # the FMU's first check (fmus/base.py _check_parameters_finite)
        if e.kind == "real" and not math.isfinite(full[e.name]):
            return f"{e.name}={full[e.name]!r}: must be finite"
    try:
        build_plant(values, modes, compiled=False)
    except ParameterError as exc:
        return table.fmu_message(exc)
    return ""


def _native_message(values: dict, modes=MODES) -> str:
    table = plant_fmu_table(modes)
    full = table.complete(values)
    vector = [float(full[e.name]) for e in table if e.kind == "real"]
    code, msg = nl.plant_fmu_check(modes, vector)
    assert code == (1 if msg else 0)
    if code:
        return msg
    # accepted by the vector checks: the substep-rate refusal needs the model
    p = PlantParameters.from_fmu_parameters(table.fields(full)["plant"], modes)
    native = nl.plant_setup(p)
    n_q = len(modes) + 1
    x_ref = np.array([full[n] for n in nl.plant_fmu_names(modes) if n.endswith("_start") and not n.startswith("d")])
    x_ref[n_q:] = 0.0
    code, omega = nl.omega_max(nl.mass_matrix(native, x_ref), native["k_diag"])
    assert code == 0
    return nl.rate_check(omega, float(full["substep_fraction"]))[1]


def _plant_invalid_cases():
    """(parameter, value, message) of INVALID_ROWS' plant rows and the non-finite row."""
    names = plant_fmu_table(MODES).names
    real = [e.name for e in plant_fmu_table(MODES) if e.kind == "real"]
    cases = [(p, v, msg.format(p=p, v=v)) for row, values, msg in INVALID_ROWS["SpaceRobotPlant"]
             for p in _expand(row, names) for v in values]
    for k, p in enumerate(real):
        for v in (math.nan, (math.inf, -math.inf)[k % 2]):
            cases.append((p, v, f"{p}={v!r}: must be finite"))
    return cases


def test_every_invalid_plant_row_gives_the_documented_message():
    cases = _plant_invalid_cases()
    assert len(cases) > 80
    bad = [(p, v, want, got) for p, v, want in cases if (got := _native_message({p: v})) != want]
    assert not bad, bad[:5]


# beyond the documented rows: the magnitude limits, the substep rate, the first of several failures
EXTRA = [{"l1": 1e300}, {"l1": 1e-13}, {"k_chi": 1e13}, {"EI2": 5e-13}, {"hub_mass1": 1e13}, {"zeta_chi": 2e12},
         {"hub_inertia2": 1e-20}, {"substep_fraction": 1e-300}, {"substep_fraction": 5e-324},
         {"k_chi": 1e12}, {"substep_fraction": 1e-5}, {"substep_fraction": 1.0}, {"l1": -0.0},
         {"l2": -1.0, "l1": 0.0}, {"hub_mass2": -1.0, "rho1": 0.0}, {"l2": 1e20, "zeta_xi1_1": -1.0},
         {"substep_fraction": 2.0, "deflection_limit": -1.0, "EI1": 1e13}, {"deflection_limit": 1e-300},
         {"chi_start": math.nan, "l0": -1.0}, {"q1_start": 3.0, "dq2_start": 1e5}, {}]


@pytest.mark.parametrize("values", EXTRA, ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items()) or "defaults")
def test_other_refusals_match_build_plant(values):
    assert _native_message(values) == _python_message(values)


@pytest.mark.parametrize("model,table", [("SlowController", slow_table), ("FastController", fast_table)])
def test_the_controllers_copies_of_the_plant(model, table):
    """A controller's plant parameters (its table's "plant." fields, the others at their
    defaults) checked as PlantParameters checks them: the rows of INVALID_ROWS that
    test_robustness.py tries on the controllers (_PLANT_ROWS at their last value), the
    non-finite values, and the magnitude limits."""
    t = table(MODES)
    carried = [e.name for e in t if e.field.startswith("plant.")]
    cases = [(p, values[-1], msg.format(p=p, v=values[-1])) for row, values, msg in _PLANT_ROWS
             for p in _expand(row, carried)]
    cases += [(p, v, f"{p}={v!r}: must be finite") for p in carried for v in (math.nan, -math.inf)]
    cases += [(p, v, None) for p in carried for v in (1e13, 1e-13)]
    assert len(cases) >= 3 * len(carried)
    defaults = {f: getattr(PlantParameters(), f) for f in ("l0", "m0", "J0", "k_chi", "lengths", "rho", "EI",
                                                            "hub_mass", "hub_inertia", "modal_damping")}
    for p, v, want in cases:
        fields = dict(defaults, **t.fields({p: v})["plant"])
        code, msg = nl.plant_params_check(MODES, fields)
        try:
            PlantParameters.nested_in(t.fields({p: v}), MODES)
            python = ""
        except ParameterError as exc:
            python = t.fmu_message(exc)
        assert msg == python, (p, v)
        if want is not None:
            assert msg == want
        assert code == (1 if msg else 0)
