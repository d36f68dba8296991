"""The scripting API (orchestrator/api.py, docs/scripting.md): the same numbers as the master
it wraps, sessions that step like a run, what FMI refuses refused, systems changed and written.

Tolerances: none. Every comparison here is of the same FMUs driven through the same calls in the
same order (the API is a layer over CoSimulation), so the numbers must be bitwise equal; any
difference would be a second code path.
"""
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import orchestrator
from orchestrator import scenarios
from orchestrator.master import CoSimulation

REPO = Path(__file__).resolve().parent.parent
T = 0.2                      # s: 200 steps of the practical scenario's 1 ms


@pytest.fixture(scope="module")
def build_dir(fmu_dir, ssp_dir, tmp_path_factory):
    """A build folder (fmus/, ssp/) that is the session's FMUs and SSPs (used with build=False)."""
    out = tmp_path_factory.mktemp("api_build")
    (out / "fmus").symlink_to(fmu_dir, target_is_directory=True)
    (out / "ssp").symlink_to(ssp_dir, target_is_directory=True)
    return out


@pytest.fixture(scope="module")
def shipped(ssp_dir):
    """practical_wAFA run by the master directly, every step recorded: what the API must give."""
    return {alg: CoSimulation(scenarios.load("practical_wAFA", ssp_dir), 1e-3, T, algorithm=alg, quiet=True).run()
            for alg in ("gauss-seidel", "jacobi")}


# ------------------------------------------------------------------------------ the names
def test_import_is_light_and_every_public_name_resolves():
    """`import orchestrator` (every `spacerobot` command) loads none of the heavy modules; each
    name in __all__ then imports from its module."""
    code = "import sys, orchestrator; print(sorted(m for m in ('numpy', 'fmpy', 'pandas') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    for name in orchestrator.__all__:
        assert getattr(orchestrator, name) is not None, name
    with pytest.raises(AttributeError, match="no attribute 'simulatee'"):
        orchestrator.simulatee


@pytest.mark.parametrize("name", ["simulate", "open_system", "load_system", "write_ssp", "default_step",
                                  "run_metrics", "stable_step", "validate"])
def test_api_functions_have_numpydoc_sections(name):
    doc = getattr(orchestrator, name).__doc__
    for section in ("Parameters\n    ----------", "Returns\n    -------", "Raises\n    ------",
                    "Examples\n    --------"):
        assert section in doc, f"{name}: no {section.split()[0]} section"


# ------------------------------------------------------------------------------ simulate
def test_simulate_is_the_master_run(build_dir, shipped, tmp_path):
    res = orchestrator.simulate("practical_wAFA", stop_time=T, build_dir=build_dir, build=False,
                                check_stability=False)
    ref = shipped["gauss-seidel"]
    assert res.names == ref.names and np.array_equal(res.values, ref.values) and np.array_equal(res.time, ref.time)
    assert res.metadata["status"] == "complete" and res.metadata["step"] == 1e-3 and res.metadata["rows"] == 201
    df = res.to_dataframe()
    assert list(df.columns) == res.names and df.index.name == "time" and df["plant.q1"].iloc[-1] == res["plant.q1"][-1]
    res.to_csv(tmp_path / "r.csv")
    assert np.array_equal(orchestrator.Results.from_csv(tmp_path / "r.csv").values, res.values)
    with pytest.raises(KeyError, match="'plant.q9' was not recorded"):
        res["plant.q9"]


def test_simulate_set_as_dict_or_text_and_its_refusals(build_dir):
    kw = dict(stop_time=0.05, build_dir=build_dir, build=False, record=["actuator.tau1"], check_stability=False)
    a = orchestrator.simulate("practical_wAFA", set={"actuator.b_l1": -8.0}, **kw)    # tau1 < 0 here
    b = orchestrator.simulate("practical_wAFA", set=["actuator.b_l1=-8"], **kw)
    c = orchestrator.simulate("practical_wAFA", **kw)
    assert np.array_equal(a.values, b.values) and not np.array_equal(a.values, c.values)
    assert a.metadata["parameters"]["actuator"]["b_l1"] == -8.0
    with pytest.raises(orchestrator.SystemSpecError, match="reference.profile is an Integer: 0.5 is not an integer"):
        orchestrator.simulate("practical_wAFA", set={"reference.profile": 0.5}, **kw)
    with pytest.raises(orchestrator.SystemSpecError, match="key 'b_r1': expected 'instance.variable'"):
        orchestrator.simulate("practical_wAFA", set={"b_r1": 8.0}, **kw)
    with pytest.raises(orchestrator.ConfigurationError, match="step=-1"):
        orchestrator.simulate("practical_wAFA", step=-1, **kw)
    with pytest.raises(orchestrator.FmuCallError, match="actuator: initialization failed") as info:
        orchestrator.simulate("practical_wAFA", set={"actuator.b_r1": -1.0}, **kw)
    assert info.value.instance == "actuator" and info.value.function == "fmi2ExitInitializationMode"


# ------------------------------------------------------------------------------ sessions
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_session_stepped_by_intervals_is_the_run(build_dir, shipped, algorithm):
    """Intervals of any length (a single step, 37, up to the end) give the run's numbers: the
    exchange at the point where an interval ended is not repeated (under Jacobi a repeat would
    read outputs after this point's inputs were set); a restored state replays them bitwise."""
    with orchestrator.open_system("practical_wAFA", stop_time=T, algorithm=algorithm, build_dir=build_dir,
                                  build=False) as system:
        assert system.time == 0.0
        system.step()
        system.advance_to(0.038)
        saved = system.save_state()
        system.advance_to(0.1)
        system.step(100)
        assert system.time == pytest.approx(T, abs=1e-15)
        first = system.results()
        q1 = system["plant.q1"]
        system.restore_state(saved)
        assert system.time == 0.038
        system.advance_to(T)
        again = system.results()
        assert system["plant.q1"] == q1
    ref = shipped[algorithm]
    for res in (first, again):
        assert res.names == ref.names and np.array_equal(res.time, ref.time) and np.array_equal(res.values, ref.values)


def test_a_session_refuses_what_fmi_refuses(build_dir):
    with orchestrator.open_system("practical_wAFA", stop_time=T, build_dir=build_dir, build=False) as system:
        system.advance_to(0.01)
        with pytest.raises(orchestrator.ConfigurationError,
                           match="cannot set reference.q_desired1 at t=0.01 s: it is a fixed parameter"):
            system.set("reference.q_desired1", 0.3)
        with pytest.raises(orchestrator.ConfigurationError, match="the connection reference.qd1 -> slow_controller.qd1"):
            system.set("slow_controller.qd1", 0.3)
        with pytest.raises(orchestrator.ConfigurationError, match="plant.q1: it is output"):
            system.set("plant.q1", 0.3)
        with pytest.raises(KeyError, match="no instance 'plnt'"):
            system["plnt.q1"]
        with pytest.raises(KeyError, match="plant has no variable 'q9'"):
            system.get("plant.q9")
        with pytest.raises(orchestrator.ConfigurationError, match="not a communication point"):
            system.advance_to(0.0105)
        with pytest.raises(orchestrator.ConfigurationError, match="beyond the stop time 0.2 s"):
            system.advance_to(0.3)
        with pytest.raises(orchestrator.ConfigurationError, match="time only runs forward"):
            system.advance_to(0.005)
        assert system.time == 0.01 and system["reference.q_desired1"] == system["reference.qd1"]


def test_a_disconnected_input_is_set_between_intervals(build_dir, shipped):
    """The slow controller's desired joint-1 angle, freed from the Reference: set to the
    Reference's value it is the shipped loop (bitwise); moved at 0.1 s, joint 1 follows."""
    spec = orchestrator.load_system("practical_wAFA", build_dir=build_dir, build=False)
    freed = spec.disconnect("slow_controller.qd1")
    assert len(freed.connections) == len(spec.connections) - 1
    with pytest.raises(orchestrator.SystemSpecError, match="no connection drives slow_controller.qd9"):
        spec.disconnect("slow_controller.qd9")
    with orchestrator.open_system(freed, stop_time=T, build=False) as system:
        system.set("slow_controller.qd1", system["reference.qd1"])
        system.advance_to(0.1)
        saved = system.save_state()
        system.advance_to(T)
        same = system.results()
        system.restore_state(saved)
        with pytest.raises(orchestrator.ConfigurationError, match="slow_controller.qd1 is a Real: 'x' is not a number"):
            system.set("slow_controller.qd1", "x")
        system.set("slow_controller.qd1", system["reference.qd1"] + 0.1)
        system.advance_to(T)
        moved = system.results()
    assert np.array_equal(same.values, shipped["gauss-seidel"].values)
    i = moved.names.index("slow_controller.tau_c1")
    k = np.searchsorted(moved.time, 0.1)
    assert np.array_equal(moved.values[:k + 1], same.values[:k + 1])     # up to the change: the same
    assert np.all(moved.values[k + 1:, i] != same.values[k + 1:, i])   # the command reacts from the next step


# ------------------------------------------------------------------------------ changing systems
def test_replace_keeps_the_wiring_and_checks_it(build_dir, fmu_dir, shipped, tmp_path):
    spec = orchestrator.load_system("practical_wAFA", build_dir=build_dir, build=False)
    mine = tmp_path / "mine" / "DeadZoneActuator.fmu"
    mine.parent.mkdir()
    shutil.copy(fmu_dir / "DeadZoneActuator.fmu", mine)
    swapped = spec.replace("actuator", mine)
    assert swapped.components["actuator"] == mine and spec.components["actuator"] != mine
    res = orchestrator.simulate(swapped, stop_time=T, build=False)
    assert np.array_equal(res.values, shipped["gauss-seidel"].values)
    with pytest.raises(orchestrator.SystemSpecError,
                       match=r"replace\('slow_controller'\): .*DeadZoneActuator.fmu has no parameter '\w+', which the "
                             r"system binds .*pass parameters="):
        spec.replace("slow_controller", fmu_dir / "DeadZoneActuator.fmu")
    with pytest.raises(orchestrator.SystemSpecError, match=r"connection actuator.tau0 -> plant.tau0: actuator has no"):
        spec.replace("actuator", fmu_dir / "Reference.fmu", parameters={})
    with pytest.raises(orchestrator.SystemSpecError, match="no instance 'actuatr'"):
        spec.replace("actuatr", mine)
    with pytest.raises(orchestrator.SystemSpecError, match="no such FMU file"):
        spec.replace("actuator", tmp_path / "none.fmu")


def test_write_ssp_gives_the_shipped_ssd_and_round_trips_changes(build_dir, ssp_dir, tmp_path):
    from orchestrator.system import ssd_of, validate_ssd
    spec = orchestrator.load_system("practical_wAFA", build_dir=build_dir, build=False)
    assert ssd_of(spec) == (scenarios.SSD_DIR / "practical_wAFA.ssd").read_text()
    changed = orchestrator.load_system(spec, set={"plant.l1": 4.0, "actuator.b_r1": 7.5}).with_settings(stop_time=3.0)
    path = orchestrator.write_ssp(changed, tmp_path / "out" / "changed.ssp")
    assert validate_ssd(zipfile.ZipFile(path).read("SystemStructure.ssd")) == []
    back = orchestrator.read_ssp(path)
    assert back.parameters == changed.parameters and back.stop_time == 3.0 and back.connections == spec.connections
    assert back.parameters["fast_controller"]["l1"] == 4.0          # plant.X set the controllers' model too
    assert spec.parameters.get("actuator", {}).get("b_r1") != 7.5          # the original is unchanged
    assert path.read_bytes() == changed.to_ssp(tmp_path / "again.ssp").read_bytes()    # reproducible
    with pytest.raises(orchestrator.SystemSpecError, match="stop_time=-1"):
        spec.with_settings(stop_time=-1)


# ------------------------------------------------------------------------------ analyses
@pytest.mark.slow
def test_metrics_stable_step_and_validate_are_the_commands(build_dir, shipped, fmu_dir, tmp_path):
    from orchestrator import report, stability
    res = shipped["gauss-seidel"]
    assert orchestrator.run_metrics(res) == report.metrics(res)
    assert orchestrator.stable_step("practical_wAFA", "jacobi", set={"slow_controller.c1": 5.0}) == \
        stability.stable_step("practical_wAFA", "jacobi", overrides=["slow_controller.c1=5"])
    folder = tmp_path / "kit"
    folder.mkdir()
    for f in fmu_dir.glob("*.fmu"):
        shutil.copy(f, folder)
    from orchestrator import validation
    validation.attach_references(folder, quiet=True)
    report_ = orchestrator.validate(folder / "DeadZoneActuator.fmu")
    assert isinstance(report_, orchestrator.ValidationReport) and report_.passed, report_.reasons
    failing = orchestrator.validate(folder / "DeadZoneActuator.fmu", set=["b_r1=6"])
    assert not failing.passed and "outputs out of tolerance" in failing.reasons[0]
