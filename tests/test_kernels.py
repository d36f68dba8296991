"""The compiled kernels (plant/kernel.c, controllers/kernel.c) against the numpy reference.

Tolerances and why:
- right-hand side (M, c, x''): 1e-12 relative to the vector's largest entry. The kernel sums
  the same products in another order (pairs f <= g instead of all f, g; no BLAS), so each
  entry differs by a few ulps of the largest term; 1e-12 leaves room for the Cholesky solve's
  condition number (~1e3 here) and no more.
- one plant step (RK4, 1 and 18 substeps): 1e-13 relative: the same RK4 arithmetic term by
  term on a right-hand side that agrees to ~1e-14.
- controllers: 1e-12 relative (the same formulas, summed in another order); the dead zone
  exactly (the same comparisons and one multiplication).
- a whole co-simulation, compiled FMUs against numpy FMUs: 1e-10 of each variable's range over
  0.2 s (2 000 coupled steps; the loop's own sensitivity amplifies the 1e-14 differences).
"""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers import compiled as cc
from controllers.dead_zone import DeadZoneParameters, actuator_output
from controllers.dsc import SlowController, SlowControllerParameters
from controllers.lqr import FastController, FastControllerParameters
from plant import native, table1
from plant.compiled import CompiledPlant, library
from plant.integrator import PlantIntegrator
from plant.model import SpaceRobotModel
from plant.parameters import PlantParameters

PLANT_LIB, PLANT_WHY = library()
CTRL_LIB, CTRL_WHY = cc.library()
pytestmark = pytest.mark.skipif(PLANT_LIB is None or CTRL_LIB is None,
                                reason=f"no compiled kernels here: {PLANT_WHY}; {CTRL_WHY}")

PLANTS = {
    "paper": PlantParameters(),
    "hubs and damping": PlantParameters(hub_mass=(1.0, 2.0), hub_inertia=(0.05, 0.05), modal_damping=(0.01,) * 5),
    "three links, one rigid": PlantParameters.for_structure((3, 0, 2)),
    "one link": PlantParameters.for_structure((1,)),
}


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


def _random_states(model, rng, n=100):
    lay = model.layout
    for _ in range(n):
        x = rng.normal(size=lay.n)
        x[lay.n_q:] *= 0.05                        # deflections of a few cm
        yield x, rng.normal(size=lay.n), 10 * rng.normal(size=lay.n_q)


@pytest.mark.parametrize("name", list(PLANTS))
def test_plant_right_hand_side_matches_numpy(name):
    model = SpaceRobotModel(PLANTS[name])
    kernel = CompiledPlant(model, PLANT_LIB)
    worst = 0.0
    for x, v, tau in _random_states(model, np.random.default_rng(3)):
        M0, c0 = model.mass_and_velocity_terms(x, v)
        M1, c1 = kernel.mass_and_velocity_terms(x, v)
        a0, a1 = model.accelerations(x, v, tau), kernel.accelerations(x, v, tau)
        worst = max(worst, _rel(M1, M0), _rel(c1, c0), _rel(a1, a0))
    assert worst < 1e-12, worst


@pytest.mark.parametrize("name", list(PLANTS))
def test_plant_invariants_match_the_models_energy_and_angular_momentum(name):
    """The FMU's energy and angular_momentum outputs come from sr_plant_invariants: against the
    model's energy and its angular momentum integrated over the mass distribution (not from M),
    to 1e-12 of their magnitude (measured 1e-15: round-off of sums of about N^2 terms)."""
    model = SpaceRobotModel(PLANTS[name])
    kernel = CompiledPlant(model, PLANT_LIB)
    for x, v, _ in _random_states(model, np.random.default_rng(5), n=30):
        energy, momentum = kernel.invariants(np.r_[x, v])
        assert abs(energy - model.energy(x, v)) <= 1e-12 * abs(model.energy(x, v))
        L = model.angular_momentum(x, v)
        scale = np.abs(model.mass_matrix(x) @ v).max()     # (|L| itself may be near 0 by chance)
        assert abs(momentum - L) <= 1e-12 * scale, (momentum, L)


@pytest.mark.parametrize("h", [5e-5, 1e-3])
@pytest.mark.parametrize("name", ["paper", "hubs and damping"])
def test_plant_step_matches_numpy(name, h):
    model = SpaceRobotModel(PLANTS[name])
    integrator = PlantIntegrator(model, compiled=True)
    for x, v, tau in _random_states(model, np.random.default_rng(4), n=10):
        y = np.r_[x, 0.1 * v]
        assert _rel(integrator.step(y, tau, h), integrator.step_numpy(y, tau, h)) < 1e-13


def test_plant_kernel_reports_a_mass_matrix_that_is_not_positive_definite():
    model = SpaceRobotModel()
    integrator = PlantIntegrator(model, compiled=True)
    y = np.zeros(2 * model.layout.n)
    y[:3] = np.nan
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        integrator.step(y, np.zeros(3), 1e-3)


@pytest.mark.parametrize("use_approximator, robust_term", [(True, False), (False, False), (True, True)])
def test_slow_controller_kernel_matches_numpy(use_approximator, robust_term):
    """(robust_term: the term not in the paper; tests/test_robust_term.py tries its boundary layer)"""
    ctrl = SlowController(SlowControllerParameters(use_approximator=use_approximator, robust_term=robust_term))
    kernel = cc.CompiledSlowController(ctrl, CTRL_LIB)
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(200):
        u = rng.normal(size=12)
        state = rng.normal(size=ctrl.n_state)
        args = (state, u[:3], u[3:6], u[6:9], u[9:])
        out = np.empty(3)
        kernel.output(state, u, out)
        worst = max(worst, _rel(out, ctrl.output(*args)))
        d = np.empty(ctrl.n_state)
        kernel.derivatives(state, u, d)
        worst = max(worst, _rel(d, ctrl.derivatives(*args)))
        for h in (5e-5, 1e-3, 0.5):
            new = np.empty(ctrl.n_state)
            kernel.update(state, u, h, new)
            worst = max(worst, _rel(new, ctrl.update(*args, h)))
    assert worst < 1e-12, worst


@pytest.mark.parametrize("design", ["continuous", "discrete"])
def test_fast_controller_kernel_matches_numpy(design):
    ctrl = FastController(FastControllerParameters(design=design))
    kernel = cc.CompiledFastController(ctrl, CTRL_LIB)
    rng = np.random.default_rng(6)
    out = np.empty(3)
    for k in range(200):
        if k == 100:                                       # a rescheduled gain follows
            ctrl.design_at(np.array(table1.Q_DESIRED) + 0.3)
            kernel.set_gain(ctrl.K)
        x = np.r_[np.array(table1.Q_DESIRED) + 0.3 * rng.normal(size=3), 0.01 * rng.normal(size=5)]
        v, tau_c = rng.normal(size=8), 20 * rng.normal(size=3)
        assert kernel.output(np.r_[x, v, tau_c], out) == 0
        assert _rel(out, ctrl.output(x[:3], v[:3], x[3:], v[3:], tau_c)) < 1e-12


@pytest.mark.parametrize("arrangement", ["slow_command", "joint_command"])
def test_dead_zone_kernel_is_exact(arrangement):
    p = DeadZoneParameters(b_l=(-5.0, -3.0), b_r=(4.0, 6.0), m_l=(0.5, 2.0), m_r=(1.5, 0.7), arrangement=arrangement)
    kernel = cc.CompiledDeadZone(p, CTRL_LIB)
    rng = np.random.default_rng(7)
    edges = [np.r_[0.0, -5.0, 6.0, 0.0, 0.0, 0.0], np.r_[1.0, 4.0, -3.0, 0.0, 0.0, 0.0]]   # on the boundaries
    out = np.empty(3)
    for u in edges + [8 * rng.normal(size=6) for _ in range(500)]:
        kernel.output(u, out)
        assert np.array_equal(out, actuator_output(u[:3], u[3:], p))


def _needed_libraries(path: Path):
    text = subprocess.run(["readelf", "-d", str(path)], capture_output=True, text=True, check=True).stdout
    return sorted(line.split("[")[1].split("]")[0] for line in text.splitlines() if "(NEEDED)" in line)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="not applicable: ELF libraries on Linux only")
@pytest.mark.skipif(shutil.which("readelf") is None, reason="readelf not installed (binutils)")
def test_libraries_need_only_libc_and_libm(fmu_dir, tmp_path):
    """The kernels inside the FMUs depend on nothing but the C library and libm."""
    import zipfile
    found = 0
    for fmu in fmu_dir.glob("*.fmu"):
        with zipfile.ZipFile(fmu) as zf:
            for name in zf.namelist():
                if name.endswith(".so") and "/srfmu_" in name:
                    lib = Path(zf.extract(name, tmp_path / fmu.stem))
                    assert set(_needed_libraries(lib)) <= {"libc.so.6", "libm.so.6"}, (fmu.name, name)
                    found += 1
    assert found == 4           # the plant's, and the controllers' in three controller FMUs


def test_build_without_compiler_uses_numpy(tmp_path):
    """No C compiler: the build says so in one line, the FMU carries the numpy path
    (`compiled_kernels` starts false) and runs, with the numbers of the compiled FMU."""
    from fmpy import read_model_description
    env = dict(os.environ, CC=str(tmp_path / "no-such-compiler"))
    code = ("from fmus.build import build_all; from pathlib import Path; import sys; "
            f"build_all(['DeadZoneActuator'], out_dir=Path({str(tmp_path / 'fmus')!r}), quiet=True)")
    res = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parent.parent, env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    notes = [line for line in res.stderr.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and "no C compiler" in notes[0] and "numpy path" in notes[0], res.stderr
    fmu = tmp_path / "fmus" / "DeadZoneActuator.fmu"
    md = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
    assert md["compiled_kernels"].start in ("false", False)
    from tests.fmu_runner import open_fmu
    with open_fmu(fmu) as (s, vr):
        s.setReal([vr["tau_c1"], vr["tau_f1"]], [10.0, 1.0])
        assert s.getReal([vr["tau1"]])[0] == 6.0        # 11 - b_r (5) with unit slope
        s.doStep(0.0, 1e-3)                               # (fmpy raises on a failing status)


def test_native_load_says_why_when_switched_off(monkeypatch):
    monkeypatch.setenv(native.ENV_SWITCH, "numpy")
    monkeypatch.setattr(native, "_loaded", {})
    lib, why = native.load("srplant", Path(native.__file__).with_name("kernel.c"))
    assert lib is None and native.ENV_SWITCH in why


def test_cosimulation_compiled_equals_numpy(fmu_dir, tmp_path):
    """The paper's loop (50 us, Gauss-Seidel, 0.2 s) with every FMU on its compiled kernel and
    with every FMU on numpy: each recorded variable agrees to 1e-10 of its range."""
    from orchestrator import scenarios
    from orchestrator.master import CoSimulation
    ssp = scenarios.build_ssps(fmu_dir, tmp_path)
    runs = []
    for compiled in (True, False):
        spec = scenarios.load("paper_wAFA", tmp_path)
        for inst in ("plant", "slow_controller", "fast_controller", "actuator"):
            spec.parameters.setdefault(inst, {})["compiled_kernels"] = compiled
        runs.append(CoSimulation(spec, 5e-5, 0.2, decimation=20, quiet=True).run())
    a, b = runs
    assert a.names == b.names and len(a.time) == 201
    scale = np.maximum(np.max(np.abs(b.values), axis=0), 1e-300)
    worst = np.max(np.abs(a.values - b.values) / scale)
    assert worst < 1e-10, worst
    assert ssp
