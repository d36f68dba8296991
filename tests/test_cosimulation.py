"""Whole co-simulations through the fmpy master: wiring, sequencing, error paths, CLI."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.dead_zone import DeadZoneParameters, actuator_output
from controllers.dsc import SlowController, SlowControllerParameters
from controllers.lqr import FastController
from controllers.reference import Reference
from orchestrator import scenarios
from orchestrator.master import CoSimulation, CoSimulationError
from orchestrator.system import Connection, SystemSpecError, SystemSpec
from plant import SpaceRobotModel, table1
from plant.integrator import PlantIntegrator

REPO = Path(__file__).resolve().parent.parent
Q = ["plant.q0", "plant.q1", "plant.q2"]


@pytest.fixture(scope="module")
def ssp_dir(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("ssp")
    scenarios.build_ssps(fmu_dir, out)
    return out


def in_process_loop(h, n_steps, use_afa=True):
    """The master's Gauss-Seidel sequence with the pure model objects, no FMI."""
    model = SpaceRobotModel()
    x0 = np.zeros(8)
    x0[:3] = table1.Q_INITIAL
    integ = PlantIntegrator(model, x0)
    ref = Reference()
    slow = SlowController(SlowControllerParameters(use_approximator=use_afa))
    fast = FastController()
    dz = DeadZoneParameters()
    y = np.concatenate([x0, np.zeros(8)])
    state = None
    qs = [y[:3].copy()]
    for k in range(n_steps):
        qd, dqd, _ = ref.at(k * h)
        q, dq = y[:3], y[8:11]
        if state is None:
            state = slow.initial_state(q, dq, qd, dqd)
        tau_c = slow.output(state, q, dq, qd, dqd)
        tau_f = fast.output(q, dq, y[3:8], y[11:], tau_c)
        tau = actuator_output(tau_c, tau_f, dz)
        y = integ.step(y, tau, h)
        state = slow.update(state, q, dq, qd, dqd, h)
        qs.append(y[:3].copy())
    return np.array(qs)


@pytest.mark.parametrize("variant", ["wAFA", "woAFA"])
def test_cosimulation_equals_in_process_loop(ssp_dir, variant):
    """The FMUs and the master add nothing to the numerics: same code, same sequence, so the
    trajectories agree to round-off (1e-9 rad over 0.05 s; chaotic growth is negligible here)."""
    h, T = 5e-5, 0.05
    spec = scenarios.load(f"paper_{variant}", ssp_dir)
    res = CoSimulation(spec, h, T, record=Q).run()
    ref = in_process_loop(h, int(round(T / h)), use_afa=(variant == "wAFA"))
    err = np.max(np.abs(res.values - ref))
    assert err < 1e-9, err
    assert np.max(np.abs(ref[-1] - ref[0])) > 1e-3       # the robot moved


def test_jacobi_differs_by_the_delay(ssp_dir):
    """Jacobi delays each feedthrough link by one step: its difference to Gauss-Seidel is
    first order in h (halving h halves it: measured ratio 0.46), not a structural offset.
    Steps of 10 and 5 us: the Jacobi loop is unstable at 20 us (see stable-step)."""
    T = 0.01
    diffs = []
    for h in (1e-5, 5e-6):
        gs = CoSimulation(scenarios.load("paper_wAFA", ssp_dir), h, T, record=Q).run()
        ja = CoSimulation(scenarios.load("paper_wAFA", ssp_dir), h, T, record=Q, algorithm="jacobi").run()
        diffs.append(np.max(np.abs(gs.values - ja.values)))
    assert 0 < diffs[0] < 1e-3, diffs
    assert 0.3 < diffs[1] / diffs[0] < 0.7, diffs


def test_step_must_divide_stop_time(ssp_dir):
    spec = scenarios.load("paper_wAFA", ssp_dir)
    with pytest.raises(ValueError, match="does not divide"):
        CoSimulation(spec, 3e-4, 0.001)


def test_unknown_override_is_named(ssp_dir):
    """An override is checked against the FMUs' parameters when it is applied; a binding that
    bypasses that (a hand-made spec) is refused by the master before the run."""
    with pytest.raises(SystemSpecError, match="plant has no parameter 'no_such_parameter'"):
        scenarios.load("paper_wAFA", ssp_dir).override(["plant.no_such_parameter=1"])
    with pytest.raises(SystemSpecError, match="nobody"):
        scenarios.load("paper_wAFA", ssp_dir).override(["nobody.x=1"])
    spec = scenarios.load("paper_wAFA", ssp_dir)
    spec.parameters.setdefault("plant", {})["no_such_parameter"] = 1.0
    with pytest.raises(CoSimulationError, match="plant.no_such_parameter"):
        CoSimulation(spec, 1e-3, 0.002).run()


def test_missing_fmu_file_is_named(ssp_dir, tmp_path):
    spec = scenarios.load("paper_wAFA", ssp_dir)
    spec.components["plant"] = tmp_path / "missing.fmu"
    with pytest.raises(CoSimulationError, match="missing.fmu"):
        CoSimulation(spec, 1e-3, 0.002).run()


def test_unit_mismatch_is_named(fmu_dir):
    spec = SystemSpec("bad", {"a": fmu_dir / "DeadZoneActuator.fmu", "p": fmu_dir / "SpaceRobotPlant.fmu"},
                      [Connection("p", "dq0", "a", "tau_c0")])
    with pytest.raises(CoSimulationError, match="unit mismatch"):
        CoSimulation(spec, 1e-3, 0.002).run()


def test_feedthrough_cycle_is_refused_with_names(fmu_dir):
    a = fmu_dir / "DeadZoneActuator.fmu"
    spec = SystemSpec("cycle", {"act1": a, "act2": a},
                      [Connection("act1", "tau0", "act2", "tau_c0"), Connection("act2", "tau0", "act1", "tau_c0")])
    with pytest.raises(CoSimulationError, match="act1 -> act2 -> act1|act2 -> act1 -> act2"):
        CoSimulation(spec, 1e-3, 0.002).run()


def test_failure_mid_run_keeps_partial_results(ssp_dir):
    """The paper's loop sampled at 1 ms diverges within milliseconds: the plant FMU refuses the
    step, the master names the instance and the time, and the results up to there are kept."""
    spec = scenarios.load("paper_wAFA", ssp_dir)
    with pytest.raises(CoSimulationError, match=r"plant: fmi2DoStep returned Discard at t=.*diverged") as info:
        CoSimulation(spec, 1e-3, 1.0, record=Q, quiet=True).run()
    partial = info.value.results
    assert partial is not None and 1 < len(partial.time) < 1001
    assert np.all(np.isfinite(partial.values))


def test_shipped_ssds_are_up_to_date(fmu_dir):
    """orchestrator/ssd/*.ssd are what `spacerobot ssd` generates from the current FMUs."""
    for sc in scenarios.SCENARIOS.values():
        assert (scenarios.SSD_DIR / f"{sc.name}.ssd").read_text() == scenarios.ssd_text(sc, fmu_dir), sc.name


def test_cli_run_writes_csv_and_metadata(tmp_path):
    out = tmp_path / "out"
    build = tmp_path / "build"
    cmd = [sys.executable, "-m", "orchestrator.cli", "--build-dir", str(build), "run", "practical_wAFA",
           "--stop-time", "0.05", "--set", "actuator.b_r1=3", "--out", str(out), "--quiet"]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    meta = json.loads((out / "practical_wAFA.json").read_text())
    assert meta["step"] == 1e-3 and meta["parameters"]["actuator"]["b_r1"] == 3.0
    assert meta["versions"]["pythonfmu"] == "0.7.0" and meta["error"] is None
    header = (out / "practical_wAFA.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "plant.q0" in header and "actuator.tau1" in header
    rows = (out / "practical_wAFA.csv").read_text().splitlines()[1:]
    assert len(rows) == 51


@pytest.mark.parametrize("args,text", [
    (["run", "nosuch"], "unknown scenario 'nosuch'"),
    (["run", "/nonexistent/x.ssp"], "x.ssp not found"),
    (["run", "paper_wAFA", "--set", "plant.l1=abc"], "'abc' is not a number"),
])
def test_cli_bad_input_is_one_line(tmp_path, ssp_dir, args, text):
    """Bad input on the command line: exit status 1, one 'error:' line naming it, no traceback."""
    (tmp_path / "build").mkdir()
    (tmp_path / "build" / "ssp").symlink_to(ssp_dir)
    cmd = [sys.executable, "-m", "orchestrator.cli", "--build-dir", str(tmp_path / "build")] + args + ["--no-build", "--quiet"]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 1
    assert "Traceback" not in res.stderr
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("error:") and text in last, res.stderr
