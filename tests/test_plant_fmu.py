"""The SpaceRobotPlant FMU through fmpy: well-formed, agrees with the pure model, self-contained."""
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from plant import SpaceRobotModel, table1
from tests.fmu_runner import open_fmu

NAMES = ["q0", "q1", "q2", "xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi"]
STATE = NAMES + ["d" + n for n in NAMES]
# against solve_ivp over 2 s: 4x the measured error (test_matches_pure_model_over_2s)
POS_TOL, VEL_TOL = 2.5e-10, 1.25e-7


@pytest.fixture(scope="module")
def plant_fmu(fmu_dir):
    return fmu_dir / "SpaceRobotPlant.fmu"


def smooth_torque(t):
    """Bounded smooth torques that excite every mode (also the 500 rad/s one)."""
    return np.array([3.0 * np.sin(2.0 * t), 2.0 * np.cos(3.0 * t) - 2.0, 0.5 * np.sin(5.0 * t)])


def run_fmu(path, t_end, h, torque, parameters=None, record=STATE):
    n = int(round(t_end / h))
    out = np.empty((n + 1, len(record)))
    taus = np.empty((n, 3))
    with open_fmu(path, parameters=parameters) as (s, vr):
        vr_out = [vr[name] for name in record]
        vr_in = [vr["tau0"], vr["tau1"], vr["tau2"]]
        out[0] = s.getReal(vr_out)
        for k in range(n):
            t = k * h
            taus[k] = torque(t)
            s.setReal(vr_in, list(taus[k]))
            s.doStep(t, h)
            out[k + 1] = s.getReal(vr_out)
    return out, taus


def reference(model, y0, t_end, h, taus):
    """The pure model by solve_ivp (DOP853, rtol 1e-11) with the same piecewise-constant input."""
    y = np.array(y0, float)
    out = [y]
    for k in range(int(round(t_end / h))):
        sol = solve_ivp(model.rhs, (k * h, (k + 1) * h), y, method="DOP853", rtol=1e-11, atol=1e-12,
                        args=(taus[k],))
        y = sol.y[:, -1]
        out.append(y)
    return np.array(out)


def test_validates(plant_fmu):
    assert validate_fmu(str(plant_fmu)) == []


def test_model_description(plant_fmu):
    md = read_model_description(str(plant_fmu))
    by_name = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables if v.causality == "input"] == ["tau0", "tau1", "tau2"]
    for name in STATE:
        assert by_name[name].causality == "output"
    for out in md.outputs:                    # states: no direct feedthrough
        assert out.dependencies == []
    assert {u.variable.name for u in md.initialUnknowns} == {v.name for v in md.modelVariables
                                                            if v.causality == "output"}
    for v in md.modelVariables:              # (FMI 2.0 gives units to Reals only)
        assert v.description and (v.type != "Real" or v.unit is not None), v.name
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    # Every Table 1 plant value is a parameter with that default.
    for name, value in [("l0", table1.L0), ("l1", 1.5), ("l2", 1.0), ("m0", table1.M0), ("J0", table1.J0),
                        ("rho1", 3.5), ("rho2", 1.1), ("EI1", 50.0), ("EI2", 50.0), ("k_chi", table1.K_CHI),
                        ("q0_start", table1.Q_INITIAL[0]), ("q2_start", table1.Q_INITIAL[2])]:
        assert float(by_name[name].start) == pytest.approx(value, rel=1e-15), name


@pytest.mark.parametrize("compiled", [True, pytest.param(False, marks=pytest.mark.slow)], ids=["compiled", "numpy"])
def test_matches_pure_model_over_2s(plant_fmu, compiled):
    """Positions within 2.5e-10 (rad, m), velocities within 1.25e-7 (rad/s, m/s) of the pure
    model at every 1 ms point over 2 s, the input a smooth torque sampled at 1 ms (issue 2), on
    both paths the FMU carries (the compiled kernel and the numpy reference).

    Tolerance: measured 5.95e-11 / 3.08e-8 (both paths, plant/integrator.py's table) times a
    margin of 4 for another platform's libm and solve_ivp's own error. The error is RK4's
    truncation error, which scales as the substep^4: a substep fraction 2x the default gives
    9.7e-10 / 5.0e-7 (16x) and 4x gives 1.0e-8 / 5.3e-6, both of which this test fails."""
    model = SpaceRobotModel()
    h, T = 1e-3, 2.0
    out, taus = run_fmu(plant_fmu, T, h, smooth_torque, parameters={"compiled_kernels": compiled})
    ref = reference(model, out[0], T, h, taus)
    pos_err = np.max(np.abs(out[:, :8] - ref[:, :8]))
    vel_err = np.max(np.abs(out[:, 8:] - ref[:, 8:]))
    print(f"max position error {pos_err:.2e}, max velocity error {vel_err:.2e}")
    assert pos_err < POS_TOL and vel_err < VEL_TOL
    assert np.max(np.abs(ref[:, 8:])) > 0.1          # the plant really moved


@pytest.mark.parametrize("h,T", [(20e-6, 0.2), (10e-3, 0.2)])
def test_accurate_for_any_step(plant_fmu, h, T):
    """The substep comes from the top natural frequency, so the communication step does not
    matter for accuracy: 20 us and 10 ms, with the same constant torque, both within the bounds."""
    model = SpaceRobotModel()
    const = lambda t: np.array([1.0, -2.0, 0.5])
    out, taus = run_fmu(plant_fmu, T, h, const)
    ref = reference(model, out[0], T, T, taus[:1])       # input constant: one reference interval
    assert np.max(np.abs(out[-1, :8] - ref[-1, :8])) < 1e-6
    assert np.max(np.abs(out[-1, 8:] - ref[-1, 8:])) < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("trajectory", [0, 1, 2])
def test_work_equals_energy_change_over_20s(plant_fmu, trajectory):
    """Over 20 s the work of the torques equals the change of T + U within 1e-6 relative. With
    tau held over a step the work of that step is exactly tau . (q(t+h) - q(t)). The 20 s
    trajectory is chaotic, so the balance is checked on three neighbours (q0(0) 1e-12 rad
    apart): one trajectory alone could meet the bound by luck (plant/integrator.py's table)."""
    h, T = 1e-3, 20.0
    q0 = table1.Q_INITIAL[0] + trajectory * 1e-12
    out, taus = run_fmu(plant_fmu, T, h, smooth_torque, parameters={"q0_start": q0}, record=NAMES[:3] + ["energy"])
    work = np.sum(taus * np.diff(out[:, :3], axis=0))
    dE = out[-1, 3] - out[0, 3]
    print(f"work {work:.9g} J, energy change {dE:.9g} J, relative mismatch {abs(dE - work) / abs(work):.2e}")
    assert abs(work) > 1.0
    assert abs(dE - work) < 1e-6 * abs(work)


def test_self_contained_in_fresh_process(plant_fmu, tmp_path):
    """Copied alone into an empty folder and run by fmpy from a fresh process whose path does
    not contain this repository: the FMU uses only what it bundles."""
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(plant_fmu, alone / "SpaceRobotPlant.fmu")
    repo = str(Path(__file__).resolve().parent.parent)
    script = textwrap.dedent("""
        import sys, fmpy
        assert not any(p.startswith(REPO) and 'site-packages' not in p for p in sys.path), sys.path
        r = fmpy.simulate_fmu('SpaceRobotPlant.fmu', stop_time=0.05, step_size=1e-3,
                              start_values={'tau1': 1.0}, output=['q1', 'dq1'])
        assert 'plant' not in sys.modules
        mods = sorted(m for m in sys.modules if m.startswith('srfmu_'))
        print(r[-1]['dq1'], mods[0])
    """).replace("REPO", repr(repo))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    res = subprocess.run([sys.executable, "-I", "-c", script], cwd=alone, env=env, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    dq1, module = res.stdout.split()
    assert float(dq1) != 0.0 and module == "srfmu_spacerobotplant"


def test_diverging_state_is_an_error_not_nan(plant_fmu):
    """A huge torque drives the state beyond any physical value: doStep fails (status not OK)
    and the outputs keep the last good state instead of NaN."""
    from fmpy.fmi1 import FMICallException
    with open_fmu(plant_fmu) as (s, vr):
        s.setReal([vr["tau2"]], [1e12])
        with pytest.raises(FMICallException):
            for k in range(100):
                s.doStep(k * 1e-3, 1e-3)
        values = s.getReal([vr[n] for n in STATE])
        assert np.all(np.isfinite(values))
