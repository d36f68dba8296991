"""Whole co-simulations through the fmpy master: wiring, sequencing, error paths, CLI."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestrator import loop as closed_loop
from orchestrator import scenarios
from orchestrator.master import CoSimulation, CoSimulationError
from orchestrator.system import Connection, SystemSpecError, SystemSpec

REPO = Path(__file__).resolve().parent.parent
Q = ["plant.q0", "plant.q1", "plant.q2"]


def in_process_loop(scenario, h, n_steps, compiled):
    """The master's Gauss-Seidel sequence on the pure models, no FMI: orchestrator/loop.py's
    composition, configured from the scenario's parameters as the FMUs configure themselves."""
    c = closed_loop.components(closed_loop.scenario_parameters(scenario), compiled=compiled)
    lay = c.layout
    N, n1 = lay.n, lay.n_q
    y = c.plant.y0
    qd, dqd, _ = c.reference.at(0.0)
    state = c.slow.initial_state(y[:n1], y[N:N + n1], qd, dqd)
    qs = [y[:n1].copy()]
    for k in range(n_steps):
        qd, dqd, _ = c.reference.at(k * h)
        y, state, _ = closed_loop.gauss_seidel_step(c, y, state, qd, dqd, h)
        qs.append(y[:n1].copy())
    return np.array(qs)


@pytest.mark.parametrize("variant", ["wAFA", "woAFA"])
def test_cosimulation_equals_in_process_loop(ssp_dir, variant):
    """The FMUs and the master add nothing to the numerics: on the numpy path (every FMU's
    compiled_kernels false, the pure models on numpy) the same code in the same sequence gives
    the same trajectory bitwise; with the FMUs' compiled kernels it agrees to 1e-9 rad over
    0.05 s (round-off of the kernels, 1e-14, grown by the loop; chaotic growth is negligible)."""
    h, T = 5e-5, 0.05
    n = int(round(T / h))
    name = f"paper_{variant}"
    numpy_path = scenarios.load(name, ssp_dir).override(
        [f"{inst}.compiled_kernels=false" for inst in ("plant", "slow_controller", "fast_controller", "actuator")])
    res = CoSimulation(numpy_path, h, T, record=Q).run()
    ref = in_process_loop(name, h, n, compiled=False)
    assert np.array_equal(res.values, ref), np.max(np.abs(res.values - ref))
    compiled = CoSimulation(scenarios.load(name, ssp_dir), h, T, record=Q).run()
    err = np.max(np.abs(compiled.values - ref))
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


def test_parameters_doc_is_up_to_date():
    """docs/parameters.md is what `spacerobot ssd` generates from the parameter tables."""
    assert (REPO / "docs" / "parameters.md").read_text() == closed_loop.parameters_markdown()


def test_plant_value_binds_everywhere(ssp_dir):
    """One place sets a plant parameter for the whole system (orchestrator/overrides.py): the
    practical SSP binds the hub inertia to the plant and both controllers; `--set plant.X`
    sets every copy; a later `--set slow_controller.X` sets that copy alone."""
    spec = scenarios.load("practical_wAFA", ssp_dir)
    for inst in ("plant", "slow_controller", "fast_controller"):
        assert spec.parameters[inst]["hub_inertia1"] == 0.05
    spec.override(["plant.l1=1.4", "plant.zeta_chi=0.01", "slow_controller.l1=1.5"])
    assert spec.parameters["plant"]["l1"] == 1.4 and spec.parameters["fast_controller"]["l1"] == 1.4
    assert spec.parameters["slow_controller"]["l1"] == 1.5          # the explicit mismatch
    assert "zeta_chi" not in spec.parameters["fast_controller"]      # the controllers model no damping


@pytest.mark.slow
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
