"""The FMUs in hosts other than our master (issue 5, README, Running the FMUs in other hosts).

- libcosim (PyPI `libcosimpy`, optional extra `external`): the shipped SSPs run unchanged, and
  agree with our master in Jacobi mode (the same algorithm) to rounding; failures are clean.
- a minimal C host (tests/c_host/host.c, compiled here with gcc): the plant FMU runs in a
  process that is not Python, given the environment the docs describe, and gives exactly the
  numbers fmpy gives.

Every external host runs in a child process: a crash there fails a test, not the session.
"""
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from orchestrator import scenarios
from orchestrator.master import CoSimulation

REPO = Path(__file__).resolve().parent.parent
C_HOST = REPO / "tests" / "c_host" / "host.c"
PLANT_OUT = ["q0", "q1", "q2", "dq0", "dq1", "dq2", "xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi",
             "dxi1_1", "dxi1_2", "dxi2_1", "dxi2_2", "dchi"]
RECORD = [f"plant.{v}" for v in PLANT_OUT] + [f"actuator.tau{i}" for i in range(3)] + \
         [f"slow_controller.tau_c{i}" for i in range(3)] + [f"fast_controller.tau_f{i}" for i in range(3)]


@pytest.fixture(scope="module")
def ssp_dir(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("ssp_external")
    scenarios.build_ssps(fmu_dir, out)
    return out


# ---------------------------------------------------------------- libcosim
def _libcosim_available():
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        return False
    return True


needs_libcosim = pytest.mark.skipif(not _libcosim_available(),
                                    reason="libcosimpy not installed (pip install -e '.[external]')")

# Runs an SSP in libcosim; prints JSON {"ok", "error", "steps", "values", "time"} on its last
# line. The time-series observer reads only the recorded variables (the last-value observer
# reads every variable of every FMU after each step: 8 ms per step here instead of 3).
_LIBCOSIM_RUN = textwrap.dedent(r"""
    import json, sys
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimLogging import log_output_level, CosimLogLevel
    from libcosimpy._internal import get_last_error_message
    ssp, step, n_steps, record, overrides = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), \
        json.loads(sys.argv[4]), json.loads(sys.argv[5])
    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_ssp_file(ssp, step_size=int(round(step * 1e9)))   # nanoseconds
    obs = CosimObserver.create_time_series(buffer_size=n_steps + 2)
    ex.add_observer(obs)
    index = {s.name.decode(): s.index for s in ex.slave_infos()}
    refs = {n: {v.name.decode(): v.reference for v in ex.slave_variables(i)} for n, i in index.items()}
    for key, value in overrides.items():
        inst, var = key.split(".")
        ex.real_initial_value(index[inst], refs[inst][var], float(value))
    wanted = [(index[i], refs[i][v]) for i, v in (r.split(".") for r in record)]
    for i, vr in wanted:
        obs.start_time_series(i, vr, CosimVariableType.REAL)
    ok, error, done = True, None, 0
    for k in range(n_steps):
        if not ex.step(1):
            ok, error = False, get_last_error_message()
            break
        done += 1
    columns = []
    for i, vr in wanted:      # the values after steps 1..done (libcosimpy drops step-number-0 rows)
        columns.append(obs.time_series_real_samples(i, vr, from_step=1, sample_count=done)[2] if done else [])
    rows = [list(r) for r in zip(*columns)]
    result = {"ok": ok, "error": error, "steps": done, "values": rows, "time": ex.status().current_time * 1e-9}
    del obs, ex
    print(json.dumps(result))
""")


def run_libcosim(ssp, step, n_steps, record=RECORD, overrides=None, timeout=600):
    res = subprocess.run([sys.executable, "-c", _LIBCOSIM_RUN, str(ssp), repr(step), str(n_steps),
                          json.dumps(record), json.dumps(overrides or {})],
                         capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"libcosim host died (rc {res.returncode}):\n{res.stderr[-3000:]}"
    lines = res.stdout.strip().splitlines()
    out = json.loads(lines[-1])
    out["values"] = np.array(out["values"]).reshape(-1, len(record))
    out["log"] = "\n".join(lines[:-1]) + res.stderr          # libcosim logs to stdout
    return out


def _jacobi_step(name, default):
    """The Jacobi step to compare at: `default`, checked against orchestrator/stability.py's
    largest stable Jacobi step when that module is there."""
    try:
        from orchestrator.stability import stable_step
    except ImportError:
        return default, None
    limit = stable_step(name, "jacobi")["step"]
    assert default < limit, f"{default} s is not a stable Jacobi step for {name} (limit {limit:.3g} s)"
    return default, limit


def jacobi_like_libcosim(spec, n_steps, step_ns):
    """Our Jacobi sequence driven directly through FMU2Slave, but with libcosim's time
    arithmetic: time points are integer nanoseconds, t_k = k ns / 1e9 and the step passed to
    fmi2DoStep is h_k = t_(k+1) - t_k in double, which is not exactly 1e-3 from k = 8 on
    (0.009 - 0.008 = 0.0009999999999999992)."""
    from tests.test_fmu_state import Fmu
    order = ["reference", "plant", "slow_controller", "fast_controller", "actuator"]
    fmus = {n: Fmu(spec.components[n], n) for n in order}
    try:
        for n in order:
            fmus[n].initialize(spec.parameters.get(n, {}))
        conns = {n: [c for c in spec.connections if c.dst == n] for n in order}
        values = {}

        def read(n):
            values.update({(n, v): x for v, x in zip(fmus[n].outputs, fmus[n].get())})

        def write(n):
            if conns[n]:
                fmus[n].slave.setReal([fmus[n].vr[c.dst_var] for c in conns[n]],
                                      [values[(c.src, c.src_var)] for c in conns[n]])
        for n in order:             # consistent values at t0 (the master's chain; libcosim iterates)
            if n != "plant":
                write(n)
            read(n)
        write("plant")
        rows = []
        for k in range(n_steps):
            t = k * step_ns / 1e9
            h = (k + 1) * step_ns / 1e9 - t
            for n in order:
                fmus[n].slave.doStep(t, h)
            for n in order:
                read(n)
            for n in order:
                write(n)
            rows.append([values[tuple(r.split("."))] for r in RECORD])
        return np.array(rows)
    finally:
        for f in fmus.values():
            f.free()


@needs_libcosim
def test_libcosim_runs_the_shipped_ssp_like_our_jacobi_master(ssp_dir):
    """practical_wAFA.ssp, unchanged, in libcosim's fixed-step algorithm at 1 ms for 0.5 s
    (Jacobi is stable up to 2.24 ms, orchestrator/stability.py). libcosim steps every FMU in
    parallel and then transfers outputs to inputs: each input is held over a step at the output
    read at the previous communication point, which is our Jacobi mode; both start from
    consistent values (libcosim iterates set/get in initialization mode, we resolve the chain
    at t0).

    1. Driven with libcosim's step sizes (see jacobi_like_libcosim) our sequence gives
       libcosim's numbers bitwise: same algorithm, same FMUs.
    2. Our master passes h = 1e-3 exactly; libcosim's steps differ from it by one ulp from
       k = 8 on, and the closed loop amplifies that to about 1e-13 of each variable's range
       over 0.5 s (measured 2.7e-13 on 1 s, where the worst absolute difference was 5.3e-12 N m
       on a 20 N m torque). Tolerance: 1e-9 of each variable's largest magnitude.
    3. Gauss-Seidel differs from both by the one-step delay, orders of magnitude more than the
       tolerance: the comparison does tell the algorithms apart."""
    h, T = _jacobi_step("practical_wAFA", 1e-3)[0], 0.5
    n = int(round(T / h))
    lc = run_libcosim(ssp_dir / "practical_wAFA.ssp", h, n)
    assert lc["ok"], lc["error"]
    assert lc["steps"] == n and abs(lc["time"] - T) < 1e-12 and lc["values"].shape == (n, len(RECORD))

    same_steps = jacobi_like_libcosim(scenarios.load("practical_wAFA", ssp_dir), n, int(round(h * 1e9)))
    assert np.array_equal(same_steps, lc["values"]), np.abs(same_steps - lc["values"]).max()

    jacobi = CoSimulation(scenarios.load("practical_wAFA", ssp_dir), h, T, algorithm="jacobi", record=RECORD,
                          quiet=True).run().values[1:]          # libcosim's rows: after steps 1..n
    gauss = CoSimulation(scenarios.load("practical_wAFA", ssp_dir), h, T, record=RECORD, quiet=True).run().values[1:]
    scale = np.abs(jacobi).max(axis=0)
    rel = np.abs(lc["values"] - jacobi).max(axis=0) / scale
    rel_gs = np.abs(lc["values"] - gauss).max(axis=0) / scale
    worst = int(np.argmax(rel))
    print(f"libcosim vs our Jacobi: max |difference| {np.abs(lc['values'] - jacobi).max():.3g}, relative "
          f"{rel.max():.3g} ({RECORD[worst]}); vs our Gauss-Seidel: relative {rel_gs.max():.3g}")
    assert np.ptp(jacobi[:, :3], axis=0).max() > 0.05            # the robot moved
    assert np.all(rel < 1e-9), dict(zip(RECORD, rel))
    assert rel_gs.max() > 1e-5, rel_gs.max()


@needs_libcosim
def test_libcosim_diverging_loop_fails_cleanly(ssp_dir):
    """The paper's loop at 1 ms diverges: libcosim stops with the failing instance named, the
    plant's error log names the coordinate and the time, and the host exits normally."""
    lc = run_libcosim(ssp_dir / "paper_wAFA.ssp", 1e-3, 100, record=["plant.q1"])
    assert not lc["ok"] and "plant" in lc["error"], lc
    assert 1 <= lc["steps"] < 100 and np.all(np.isfinite(lc["values"]))
    assert "beyond the small-deflection bound" in lc["log"] or "diverged" in lc["log"], lc["log"][-2000:]


@needs_libcosim
def test_libcosim_invalid_parameter_fails_cleanly(ssp_dir):
    """An invalid parameter given through libcosim's initial values: the plant's error log names
    it, the first step fails, the host exits normally. (Had the FMU refused with fmi2Fatal
    from fmi2ExitInitializationMode, libcosim would abort: the exception leaves its thread
    pool and std::terminate kills the process; that is why our FMUs refuse by logging.)"""
    lc = run_libcosim(ssp_dir / "practical_wAFA.ssp", 1e-3, 5, record=["plant.q1"], overrides={"plant.l1": -1.0})
    assert not lc["ok"] and "plant" in lc["error"] and lc["steps"] == 0, lc
    assert "initialization rejected: l1=-1.0: must be > 0" in lc["log"], lc["log"][-2000:]


def test_external_extra_is_declared():
    """pyproject's optional extra `external` names libcosimpy, and scripts/setup.sh installs it."""
    text = (REPO / "pyproject.toml").read_text()
    assert "external = [" in text and "libcosimpy" in text.split("external = [", 1)[1].split("]", 1)[0]
    assert "external" in (REPO / "scripts" / "setup.sh").read_text()


# ---------------------------------------------------------------- a C host
def _fmi_headers():
    import fmpy
    d = Path(fmpy.__file__).parent / "c-code"
    return d if (d / "fmi2FunctionTypes.h").is_file() else None


def _libpython():
    """The shared libpython of the interpreter running the tests (the FMUs' Python)."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return None
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    for d in (sysconfig.get_config_var("LIBDIR"), sys.base_prefix + "/lib"):
        if d and (Path(d) / name).is_file():
            return Path(d) / name
    return None


def host_environment(preload=True):
    """What README, Running the FMUs in other hosts prescribes: the base Python as PYTHONHOME, the venv's
    site-packages (numpy, scipy) on PYTHONPATH, libpython in the global symbol scope."""
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"),
           "PYTHONHOME": sys.base_prefix,
           "PYTHONPATH": sysconfig.get_paths()["purelib"]}
    if preload:
        env["LD_PRELOAD"] = str(_libpython())
    return env


@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    if _fmi_headers() is None:
        pytest.skip("fmpy's FMI 2.0 headers not found")
    if _libpython() is None:
        pytest.skip("this Python has no shared libpython: a non-Python host cannot embed it")
    out = tmp_path_factory.mktemp("c_host") / "host"
    res = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-O1", f"-I{_fmi_headers()}",
                          "-o", str(out), str(C_HOST), "-ldl"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return out


@pytest.fixture(scope="module")
def plant_unzipped(fmu_dir, tmp_path_factory):
    d = tmp_path_factory.mktemp("plant_fmu")
    with zipfile.ZipFile(fmu_dir / "SpaceRobotPlant.fmu") as z:
        z.extractall(d)
    return d


PLANT_RECORD = ["q0", "q1", "q2", "energy"]
TAU = [1.0, -2.0, 0.5]
N_STEPS, STEP = 100, 1e-3


def run_c_host(host, unzipped, md, params="", tau=TAU, env=None, n_steps=N_STEPS):
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs = ",".join(f"{vr[f'tau{i}']}={t!r}" for i, t in enumerate(tau))
    outputs = ",".join(str(vr[n]) for n in PLANT_RECORD)
    return subprocess.run([str(host), str(unzipped), md.coSimulation.modelIdentifier, md.guid, str(n_steps),
                           repr(STEP), params, inputs, outputs],
                          env=host_environment() if env is None else env, capture_output=True, text=True,
                          timeout=300)


def fmpy_run(fmu, params=None):
    """The same experiment through fmpy in this process."""
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(fmu))
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="fmpy")
    s.instantiate()
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        for name, value in (params or {}).items():
            s.setReal([vr[name]], [value])
        s.exitInitializationMode()
        rows = []
        for k in range(N_STEPS + 1):
            t = k * STEP
            if k < N_STEPS:
                s.setReal([vr[f"tau{i}"] for i in range(3)], TAU)
            rows.append([t] + s.getReal([vr[n] for n in PLANT_RECORD]))
            if k < N_STEPS:
                s.doStep(t, STEP)
        s.terminate()
    finally:
        s.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
    return np.array(rows)


def test_c_host_runs_the_plant_exactly_like_fmpy(c_host, plant_unzipped, fmu_dir):
    """The C host (instantiate with a logger, setup/enter/exit initialization, tau set and held,
    100 doSteps of 1 ms, q and energy read at every point, terminate, free) in a process that
    only has the documented environment gives bitwise the numbers fmpy gives (same Python code
    on the same doubles; %.17g round-trips)."""
    md = read_model_description(str(fmu_dir / "SpaceRobotPlant.fmu"))
    res = run_c_host(c_host, plant_unzipped, md)
    assert res.returncode == 0, res.stderr
    got = np.array([[float(x) for x in line.split()] for line in res.stdout.splitlines()])
    want = fmpy_run(fmu_dir / "SpaceRobotPlant.fmu")
    assert got.shape == (N_STEPS + 1, 1 + len(PLANT_RECORD))
    assert np.array_equal(got, want), np.abs(got - want).max()
    assert np.ptp(got[:, 1:4], axis=0).max() > 1e-4 and got[-1, 4] > 0      # it moved, took energy


def test_c_host_gets_the_parameter_error_through_its_logger(c_host, plant_unzipped, fmu_dir):
    """An invalid parameter from the C host: the logger callback receives the error naming it,
    the first doStep is refused, the host frees the instance and exits normally (status 1)."""
    md = read_model_description(str(fmu_dir / "SpaceRobotPlant.fmu"))
    l1 = {v.name: v.valueReference for v in md.modelVariables}["l1"]
    res = run_c_host(c_host, plant_unzipped, md, params=f"{l1}=-1.0", n_steps=5)
    assert res.returncode == 1, (res.returncode, res.stderr)
    assert "initialization rejected: l1=-1.0: must be > 0" in res.stderr
    assert "error: fmi2DoStep returned Discard at t=0" in res.stderr


def test_c_host_needs_libpython_in_the_global_scope(c_host, plant_unzipped, fmu_dir):
    """Without libpython preloaded the FMU library does not even load (its Python symbols are
    left to the host process): a clean dlopen error, which README, Running the FMUs in other hosts quotes. With
    FMI_HOST_LIBPYTHON (the host dlopens it RTLD_GLOBAL itself) instead of LD_PRELOAD it runs."""
    md = read_model_description(str(fmu_dir / "SpaceRobotPlant.fmu"))
    res = run_c_host(c_host, plant_unzipped, md, env=host_environment(preload=False), n_steps=2)
    assert res.returncode == 1 and "undefined symbol: _Py" in res.stderr, res.stderr
    env = dict(host_environment(preload=False), FMI_HOST_LIBPYTHON=str(_libpython()))
    res = run_c_host(c_host, plant_unzipped, md, env=env, n_steps=2)
    assert res.returncode == 0 and len(res.stdout.splitlines()) == 3, res.stderr


def test_c_host_without_site_packages_fails_at_instantiate(c_host, plant_unzipped, fmu_dir):
    """PYTHONPATH without numpy: fmi2Instantiate returns NULL with the import error logged."""
    md = read_model_description(str(fmu_dir / "SpaceRobotPlant.fmu"))
    env = host_environment()
    env.pop("PYTHONPATH")
    res = run_c_host(c_host, plant_unzipped, md, env=env, n_steps=2)
    assert res.returncode == 1 and "No module named 'numpy'" in res.stderr and "fmi2Instantiate failed" in res.stderr
