"""The FMUs in hosts other than our master (docs/hosts.md).

- libcosim (PyPI `libcosimpy`, optional extra `external`): the shipped SSPs run unchanged, and
  agree with our master in Jacobi mode (the same algorithm) to rounding; failures are clean.
- Ecos (PyPI `ecospy`, extra `external`): the shipped SSPs, called as docs/hosts.md says, give
  our Jacobi master's results; the `ecos` command-line tool runs every FMU and an SSP and exits
  cleanly.
- a minimal C host (tests/c_host/host.c, compiled here with gcc): the plant FMU runs in a
  process that is not Python, given the environment the docs describe, and gives exactly the
  numbers fmpy gives; every FMU exits cleanly from it (pythonfmu 0.7's exit order,
  fmus/pythonfmu_compat.py workaround 3).
- fmpy's own SSP runner: what docs/hosts.md says of it holds.

Every external host runs in a child process: a crash there fails a test, not the session.
"""
import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from fmpy import read_model_description

from fmus.registry import FMUS
from orchestrator import hosts, scenarios
from orchestrator.fmu import Fmu
from orchestrator.master import CoSimulation

REPO = Path(__file__).resolve().parent.parent
C_HOST = REPO / "tests" / "c_host" / "host.c"
PLANT_OUT = ["q0", "q1", "q2", "dq0", "dq1", "dq2", "xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi",
             "dxi1_1", "dxi1_2", "dxi2_1", "dxi2_2", "dchi"]
RECORD = [f"plant.{v}" for v in PLANT_OUT] + [f"actuator.tau{i}" for i in range(3)] + \
         [f"slow_controller.tau_c{i}" for i in range(3)] + [f"fast_controller.tau_f{i}" for i in range(3)]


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


@needs_libcosim
def test_libcosim_runs_the_shipped_ssp_like_our_jacobi_master(ssp_dir):
    """practical_wAFA.ssp, unchanged, in libcosim's fixed-step algorithm at 1 ms for 0.5 s
    (Jacobi is stable up to 2.24 ms, orchestrator/stability.py). libcosim steps every FMU in
    parallel and then transfers outputs to inputs: each input is held over a step at the output
    read at the previous communication point, which is our Jacobi mode; both start from
    consistent values (libcosim iterates set/get in initialization mode, we resolve the chain
    at t0).

    1. With libcosim's time arithmetic (integer nanoseconds, t_k = k n / 1e9 and
       h_k = t_(k+1) - t_k, which is one ulp off 1e-3 from k = 8 on) our Jacobi master gives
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

    same_steps = CoSimulation(scenarios.load("practical_wAFA", ssp_dir), h, T, algorithm="jacobi", record=RECORD,
                              quiet=True, ticks_per_second=1_000_000_000).run().values[1:]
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
    plant's error log names the coordinate (beyond the 0.5 m bound) and the time (that of the
    step libcosim could not complete), and the host exits normally."""
    import re
    lc = run_libcosim(ssp_dir / "paper_wAFA.ssp", 1e-3, 100, record=["plant.q1"])
    assert not lc["ok"] and lc["error"].startswith("Simulation error: plant:"), lc
    assert 1 <= lc["steps"] < 100 and np.all(np.isfinite(lc["values"]))
    # the plant's error names the FMU, the coordinate and the time: the end of the refused step
    found = re.findall(r"plant: (xi\d_\d|chi)=(\S+) m at t=(\S+): beyond the small-deflection bound", lc["log"])
    assert len(found) == 1, lc["log"][-2000:]
    coordinate, value, t = found[0]
    assert float(t) == pytest.approx((lc["steps"] + 1) * 1e-3, abs=1e-12) and abs(float(value)) > 0.5, found


@needs_libcosim
def test_libcosim_invalid_parameter_fails_cleanly(ssp_dir):
    """An invalid parameter given through libcosim's initial values: the plant's error log names
    it, the first step fails, the host exits normally. (Had the FMU refused with fmi2Fatal
    from fmi2ExitInitializationMode, libcosim would abort: the exception leaves its thread
    pool and std::terminate kills the process; that is why our FMUs refuse by logging.)"""
    lc = run_libcosim(ssp_dir / "practical_wAFA.ssp", 1e-3, 5, record=["plant.q1"], overrides={"plant.l1": -1.0})
    assert not lc["ok"] and lc["error"].startswith("Simulation error: plant:") and lc["steps"] == 0, lc
    assert "plant: initialization rejected: l1=-1.0: must be > 0" in lc["log"], lc["log"][-2000:]
    assert "plant: doStep refused (initialization rejected: l1=-1.0: must be > 0)" in lc["log"], lc["log"][-2000:]


def test_external_extra_is_declared():
    """pyproject's optional extra `external` names libcosimpy, ecospy and tbb (its undeclared
    libtbb), and scripts/setup.sh installs it."""
    text = (REPO / "pyproject.toml").read_text()
    extra = text.split("external = [", 1)[1].split("]", 1)[0]
    assert all(name in extra for name in ("libcosimpy", "ecospy", "tbb"))
    assert "external" in (REPO / "scripts" / "setup.sh").read_text()


# ---------------------------------------------------------------- a C host
def _fmi_headers():
    import fmpy
    d = Path(fmpy.__file__).parent / "c-code"
    return d if (d / "fmi2FunctionTypes.h").is_file() else None


def _libpython():
    return hosts.libpython()


def host_environment(preload=True):
    """What docs/hosts.md prescribes (orchestrator/hosts.py): the base Python as PYTHONHOME, the
    venv's site-packages (numpy, scipy) on PYTHONPATH, libpython in the global symbol scope."""
    return dict(hosts.host_environment(preload), PATH=os.environ.get("PATH", "/usr/bin:/bin"))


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


def blas_kernel_choice():
    """This process's OpenBLAS settings (OPENBLAS_CORETYPE and the like). OpenBLAS picks its
    kernels by CPU unless told: on a machine whose environment sets OPENBLAS_CORETYPE=Haswell but
    whose CPU has AVX-512, a host process without it runs numpy's linear algebra on other
    kernels, and the plant's numbers differ from this process's in the last bits (measured: 227
    of 505 values, by at most 1.1e-15). A host started from the user's shell inherits them."""
    return {k: v for k, v in os.environ.items() if k.startswith("OPENBLAS_")}


def run_c_host(host, unzipped, md, params="", tau=TAU, env=None, n_steps=N_STEPS):
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs = ",".join(f"{vr[f'tau{i}']}={t!r}" for i, t in enumerate(tau))
    outputs = ",".join(str(vr[n]) for n in PLANT_RECORD)
    return subprocess.run([str(host), str(unzipped), md.coSimulation.modelIdentifier, md.guid, str(n_steps),
                           repr(STEP), params, inputs, outputs],
                          env=dict(host_environment(), **blas_kernel_choice()) if env is None else env,
                          capture_output=True, text=True,
                          timeout=300)


def fmpy_run(fmu, params=None):
    """The same experiment through fmpy in this process (the FMU driver, orchestrator/fmu.py)."""
    f = Fmu(fmu, "fmpy").instantiate()
    try:
        f.initialize(params)
        rows = []
        for k in range(N_STEPS + 1):
            t = k * STEP
            if k < N_STEPS:
                f.set([f"tau{i}" for i in range(3)], TAU)
            rows.append([t] + list(f.get(PLANT_RECORD)))
            if k < N_STEPS:
                f.slave.doStep(t, STEP)
    finally:
        failure = f.free()
    assert failure is None, failure
    return np.array(rows)


def test_c_host_runs_the_plant_exactly_like_fmpy(c_host, plant_unzipped, fmu_dir):
    """The C host (instantiate with a logger, setup/enter/exit initialization, tau set and held,
    100 doSteps of 1 ms, q and energy read at every point, terminate, free) in a process that
    only has the documented environment (plus this process's OpenBLAS kernel choice,
    `blas_kernel_choice`) gives bitwise the numbers fmpy gives (same Python code on the same
    doubles; %.17g round-trips)."""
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
    left to the host process): a clean dlopen error, which docs/hosts.md quotes. With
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


# ---------------------------------------------------------------- every FMU exits cleanly
HEAP_MESSAGE = ("free()", "corrupted", "double free", "malloc()", "munmap_chunk", "Segmentation fault")
ALL_FMUS = [e.model for e in FMUS]
EXIT_RUNS = 10


@pytest.fixture(scope="module")
def unzipped(fmu_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("unzipped")
    for name in ALL_FMUS:
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            z.extractall(root / name)
    return root


def _generic_run(host, folder, md, n_steps=10):
    """10 steps of 1 ms with every Real input at 0.1, the first outputs printed."""
    real = [v for v in md.modelVariables if v.type == "Real"]
    inputs = ",".join(f"{v.valueReference}=0.1" for v in real if v.causality == "input")
    outputs = ",".join(str(v.valueReference) for v in real if v.causality == "output")
    return subprocess.run([str(host), str(folder), md.coSimulation.modelIdentifier, md.guid, str(n_steps), "1e-3",
                           "", inputs, outputs], env=host_environment(), capture_output=True, text=True, timeout=300)


@pytest.mark.slow
@pytest.mark.parametrize("name", ALL_FMUS)
def test_every_fmu_exits_cleanly_from_a_c_host(c_host, unzipped, fmu_dir, name):
    """Instantiate, initialize, 10 steps, terminate, free, exit, 10 times per FMU: status 0 and
    no heap message every time. Before the exit-order fix 19 of 25 such runs crashed inside
    Py_FinalizeEx (scipy's _uarray static released after... see fmus/pythonfmu_compat.py)."""
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    with ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(lambda _: _generic_run(c_host, unzipped / name, md), range(EXIT_RUNS)))
    for r in runs:
        assert r.returncode == 0 and len(r.stdout.splitlines()) == 11, (r.returncode, r.stderr[-2000:])
        assert not any(m in r.stderr for m in HEAP_MESSAGE), r.stderr[-2000:]


def test_the_fmu_library_stays_loaded_after_dlclose(unzipped):
    """The exit-order fix registers a function of the FMU's library with __cxa_atexit: that is
    safe only because glibc never unloads pythonfmu 0.7.0's library (its STB_GNU_UNIQUE
    symbols). Checked in a child process: dlopen, dlclose, and the library is still there."""
    lib = unzipped / "DeadZoneActuator" / "binaries" / "linux64" / "DeadZoneActuator.so"
    code = textwrap.dedent(f"""
        import ctypes, os
        h = ctypes.CDLL({str(lib)!r}, mode=os.RTLD_NOW | os.RTLD_GLOBAL)
        ctypes.CDLL(None).dlclose(ctypes.c_void_p(h._handle))
        ctypes.CDLL({str(lib)!r}, mode=os.RTLD_NOLOAD)       # OSError if it was unloaded
        print("still loaded")
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "still loaded" in res.stdout, res.stderr


# ---------------------------------------------------------------- Ecos
def _ecos_available():
    try:
        hosts.import_ecospy()
    except ImportError:
        return False
    return True


needs_ecos = pytest.mark.skipif(not _ecos_available(), reason="ecospy not installed (pip install -e '.[external]')")

# Runs an SSP in Ecos as docs/hosts.md tells a user to; prints JSON {"values", "names", "checks"}.
_ECOS_RUN = textwrap.dedent(r"""
    import json, sys
    from orchestrator.hosts import import_ecospy
    EcosSimulation = import_ecospy().EcosSimulation
    ssp, step, n_steps, names, checks = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), \
        json.loads(sys.argv[4]), json.loads(sys.argv[5])
    sim = EcosSimulation(step_size=step, ssp_path=ssp)
    sim.init(parameter_set=sys.argv[6])              # the SSP's one parameter set: the scenario's name
    got = {k: getattr(sim, "get_" + kind)(k) for k, kind in checks.items()}
    rows = []
    for k in range(n_steps):
        sim.step()
        rows.append([sim.get_real(n) for n in names])
    sim.terminate()
    sim.free()
    print(json.dumps({"values": rows, "checks": got}))
""")
# (Ecos name, our master's record): plant states; what the plant and the actuator receive
ECOS_COMPARED = ([(f"plant::{v}", f"plant.{v}") for v in PLANT_OUT]
                 + [(f"plant::tau{i}", f"actuator.tau{i}") for i in range(3)]
                 + [(f"actuator::tau_c{i}", f"slow_controller.tau_c{i}") for i in range(3)]
                 + [(f"actuator::tau_f{i}", f"fast_controller.tau_f{i}") for i in range(3)])


def run_ecos(ssp, step, n_steps, names, checks, parameter_set):
    res = subprocess.run([sys.executable, "-c", _ECOS_RUN, str(ssp), repr(step), str(n_steps), json.dumps(names),
                          json.dumps(checks), parameter_set], capture_output=True, text=True, timeout=600, cwd=REPO)
    assert res.returncode == 0, f"Ecos host died (rc {res.returncode}):\n{res.stderr[-3000:]}"
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["log"] = res.stdout + res.stderr
    return out


@needs_ecos
@pytest.mark.parametrize("name", ["practical_wAFA", "practical_woAFA"])
def test_ecos_runs_the_shipped_ssp_like_our_jacobi_master(ssp_dir, name):
    """The shipped SSP in Ecos (EcosSimulation(ssp_path), init(parameter_set=<scenario>)) at 1 ms
    for 0.3 s: every parameter binding of the SSP (all 10, read from the SSP itself) is applied
    (read back from Ecos after init, typed), and the plant's states and the torques the plant
    and the actuator receive equal our Jacobi master's bitwise (Ecos is Jacobi: every FMU
    steps, then outputs go to inputs; the same FMUs on the same doubles, and Ecos's time
    arithmetic gives the same step). Ecos reads a feedthrough FMU's outputs after its new inputs
    are set, so what its inputs receive is the comparable quantity, not its outputs."""
    import re
    h, T = 1e-3, 0.3
    n = int(round(T / h))
    spec = scenarios.load(name, ssp_dir)
    kinds = {bool: "bool", int: "integer", float: "real"}
    bindings = {f"{inst}::{var}": value for inst, values in spec.parameters.items() for var, value in values.items()}
    with zipfile.ZipFile(ssp_dir / f"{name}.ssp") as z:
        assert len(bindings) == len(re.findall(r"<ssv:Parameter ", z.read("SystemStructure.ssd").decode())) == 10
    checks = {k: kinds[type(v)] for k, v in bindings.items()}
    ec = run_ecos(ssp_dir / f"{name}.ssp", h, n, [e for e, _ in ECOS_COMPARED], checks, name)
    assert ec["checks"] == bindings, ec["checks"]
    assert all(type(ec["checks"][k]) is type(v) for k, v in bindings.items()), ec["checks"]
    ours = CoSimulation(spec, h, T, algorithm="jacobi", record=[r for _, r in ECOS_COMPARED],
                        quiet=True).run().values[1:]
    got = np.array(ec["values"])
    assert got.shape == ours.shape == (n, len(ECOS_COMPARED))
    assert np.array_equal(got, ours), {r: float(d) for (_, r), d in zip(ECOS_COMPARED, np.abs(got - ours).max(axis=0))}
    assert np.ptp(ours[:, :3], axis=0).max() > 0.01


@pytest.fixture(scope="module")
def ecos_tool():
    if not _ecos_available():
        pytest.skip("ecospy not installed")
    return hosts.ecos_command()


def _ecos_cli(ecos_tool, target, cwd, extra=(), level="warn"):
    argv, env = ecos_tool
    env = dict(env, PATH=os.environ.get("PATH", "/usr/bin:/bin"))
    return subprocess.run(argv + ["simulate", "--path", str(target), "--stepSize", "0.001", "--stopTime", "0.0101",
                                  "--noParallel", "-l", level, *extra],
                          env=env, cwd=cwd, capture_output=True, text=True, timeout=300)


@pytest.mark.slow
@pytest.mark.parametrize("name", ALL_FMUS + ["practical_wAFA.ssp"])
def test_ecos_tool_runs_and_exits_cleanly(ecos_tool, fmu_dir, ssp_dir, tmp_path, name):
    """The `ecos` command-line tool, 10 runs each on every FMU and on a shipped SSP (with its
    parameter set): exit status 0 and no heap message every time (before the exit-order fix,
    four of the five FMUs and the SSP crashed at exit, status 139); the SSP run writes its CSV."""
    ssp = name.endswith(".ssp")
    target = ssp_dir / name if ssp else fmu_dir / f"{name}.fmu"
    extra = ("--parameterSet", "practical_wAFA") if ssp else ("--noCsv",)
    with ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(lambda k: _ecos_cli(ecos_tool, target, tmp_path / str(k), extra),
                             [(tmp_path / str(k)).mkdir() or k for k in range(EXIT_RUNS)]))
    for r in runs:
        assert r.returncode == 0, (r.returncode, (r.stdout + r.stderr)[-2000:])
        assert not any(m in r.stdout + r.stderr for m in HEAP_MESSAGE), (r.stdout + r.stderr)[-2000:]
    if ssp:
        csv = (tmp_path / "0" / "practical_wAFA.csv").read_text().splitlines()
        assert len(csv) == 12 and "plant::q1" in csv[0]          # t = 0 and 11 steps


# ---------------------------------------------------------------- a step the design cannot hold
@needs_libcosim
def test_libcosim_paper_loop_at_1ms_warns_naming_the_step(ssp_dir):
    """The paper's FMUs at 1 ms in libcosim: the fast controller's warning names the step and its
    limit at the first step, before the plant reports the divergence."""
    lc = run_libcosim(ssp_dir / "paper_wAFA.ssp", 1e-3, 20, record=["plant.q1"])
    first_warning = lc["log"].find("communication step 0.001 s at t=0 is beyond")
    assert first_warning >= 0, lc["log"][-3000:]
    assert "the largest step the continuous LQR's fast subsystem tolerates" in lc["log"]
    divergence = lc["log"].find("diverged")
    assert divergence < 0 or first_warning < divergence


@needs_ecos
def test_ecos_paper_loop_at_1ms_warns_naming_the_step(ecos_tool, ssp_dir, tmp_path):
    """The same in the ecos tool, run as docs/hosts.md says (--debugLogging -l debug: Ecos shows
    FMU messages only then, and pythonfmu forwards them only with debug logging on): the
    warning naming the step comes first, then the plant's divergence message."""
    r = _ecos_cli(ecos_tool, ssp_dir / "paper_wAFA.ssp", tmp_path,
                  ("--parameterSet", "paper_wAFA", "--noCsv", "--debugLogging"), level="debug")
    log = r.stdout + r.stderr
    warning = log.find("communication step 0.001 s at t=0 is beyond")
    assert warning >= 0, log[-3000:]
    assert warning < log.find("beyond the small-deflection bound"), log[-3000:]


# ---------------------------------------------------------------- the SSD files
@pytest.mark.parametrize("name", list(scenarios.SCENARIOS))
def test_shipped_ssds_validate_against_ssp_1_0(name):
    """Each shipped SSD: valid against fmpy's SSP 1.0 schemas (SSD, and SSV for the inline
    parameter sets), every connector unit defined in ssd:Units, one parameter set named after
    the scenario, and the scenario's stop time in DefaultExperiment."""
    from xml.etree import ElementTree
    from orchestrator.system import SSD_NS, validate_ssd
    text = (scenarios.SSD_DIR / f"{name}.ssd").read_text()
    assert validate_ssd(text) == []
    root = ElementTree.fromstring(text)
    assert {ps.get("name") for ps in root.iter(f"{{{SSD_NS['ssv']}}}ParameterSet")} == {name}
    assert float(root.find("ssd:DefaultExperiment", SSD_NS).get("stopTime")) == scenarios.SCENARIOS[name].stop_time


def test_validate_ssd_finds_an_undefined_unit():
    from orchestrator.system import validate_ssd
    text = (scenarios.SSD_DIR / "practical_wAFA.ssd").read_text()
    broken = text.replace('<ssc:Unit name="rad/s2">', '<ssc:Unit name="rad/s3">')
    assert any("unit 'rad/s2' is not defined" in p for p in validate_ssd(broken))


# ---------------------------------------------------------------- fmpy's SSP runner
def test_fmpy_simulate_ssp_does_what_the_docs_say(ssp_dir):
    """docs/hosts.md on fmpy 0.3.32's simulate_ssp: the shipped SSP loads and runs (Jacobi, at
    the given step) once the parameters are passed as fmpy wants them (hosts.fmpy_parameter_set:
    typed values, names prefixed by the component), but every input starts at 0.0 with no
    exchange at t = 0, so the first step runs the slow controller from zero inputs: its filter
    latches v2d(0) = 0 and the joint torque of the first steps is kN m instead of tens. The
    result therefore differs from our Jacobi master: measured 0.118 rad in q1 over 0.3 s. Rows
    are labelled with the step's start time."""
    from fmpy.ssp.simulation import simulate_ssp
    ssp = ssp_dir / "practical_wAFA.ssp"
    h, T = 1e-3, 0.3
    r = simulate_ssp(str(ssp), stop_time=T, step_size=h, parameter_set=hosts.fmpy_parameter_set(ssp))
    n = int(round(T / h))
    assert len(r) == n                                        # one row per step, none for t = 0,
    assert r["time"][0] == 0.0 and r["time"][-1] == pytest.approx(T - h)     # labelled with its start
    torques = [f"actuator.tau{i}" for i in range(3)]
    ours = CoSimulation(scenarios.load("practical_wAFA", ssp_dir), h, T, algorithm="jacobi",
                        record=["plant.q1"] + torques, quiet=True).run()
    kick = max(np.max(np.abs(r[name][:5])) for name in torques)
    print(f"fmpy's first-step torque {kick:.0f} N m; ours at most {max(np.max(np.abs(ours[n])) for n in torques):.0f}")
    assert kick > 500.0                                                    # the first-step kick
    assert max(np.max(np.abs(ours[name])) for name in torques) < 100.0
    assert 0.05 < np.max(np.abs(r["plant.q1"] - ours["plant.q1"][1:])) < 0.5


def test_fmpy_simulate_ssp_applies_no_binding_without_a_parameter_set(ssp_dir):
    """docs/hosts.md: without `parameter_set` fmpy's simulate_ssp applies none of the SSP's
    bindings (it never reads the components' ParameterBindings), so practical_woAFA runs the
    paper's plant with the continuous LQR at 1 ms, which the plant refuses within steps
    (fmi2Discard, fmpy raises); with the bindings passed (hosts.fmpy_parameter_set) the same
    call runs (test_fmpy_simulate_ssp_does_what_the_docs_say)."""
    from fmpy.fmi1 import FMICallException
    from fmpy.ssp.simulation import simulate_ssp
    with pytest.raises(FMICallException) as info:
        simulate_ssp(str(ssp_dir / "practical_woAFA.ssp"), stop_time=0.3, step_size=1e-3)
    assert info.value.status == 2                                       # fmi2Discard


def test_fmpy_simulate_ssp_applies_an_ssd_boolean_false_as_true(ssp_dir):
    """docs/hosts.md: fmpy reads an SSD's `<ssv:Boolean value="false"/>` as the string 'false'
    and sets a Boolean to `value != 0.0`, i.e. True. Here: fmpy's own reading of
    practical_woAFA's binding use_approximator = false, passed in the parameter set, gives
    exactly the run with True, and not the one with False (0.15 mrad apart in q1 over 0.05 s)."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd
    ssp = ssp_dir / "practical_woAFA.ssp"
    slow = next(c for c in read_ssd(str(ssp)).system.elements if c.name == "slow_controller")
    read = [p for b in slow.parameterBindings for pv in b.parameterValues for p in pv.parameters
            if p.name == "use_approximator"]
    assert [(p.type, p.value) for p in read] == [("Boolean", "false")]      # a string, as fmpy reads it
    base = hosts.fmpy_parameter_set(ssp)

    def q1_with(value):
        ps = ParameterSet(name=base.name, parameters=[
            Parameter(name=p.name, type=p.type, value=value if p.name == "slow_controller.use_approximator" else p.value)
            for p in base.parameters])
        return simulate_ssp(str(ssp), stop_time=0.05, step_size=1e-3, parameter_set=ps)["plant.q1"]
    as_read, true, false = q1_with(read[0].value), q1_with(True), q1_with(False)
    assert np.array_equal(as_read, true)
    assert np.abs(true - false).max() > 1e-5


def test_fmpy_simulate_ssp_shows_no_fmu_message(ssp_dir, capfd):
    """docs/hosts.md: simulate_ssp instantiates without logging and never turns debug logging
    on, so the FMUs' messages never appear: the paper loop at 1 ms, where the FastController
    warns at the first step and the plant refuses a step (both shown by our master, libcosim and
    Ecos), ends in fmpy's bare `fmi2DoStep failed with status 2 (discard)` and nothing on
    stdout or stderr."""
    from fmpy.fmi1 import FMICallException
    from fmpy.ssp.simulation import simulate_ssp
    ssp = ssp_dir / "paper_wAFA.ssp"
    capfd.readouterr()
    with pytest.raises(FMICallException) as info:
        simulate_ssp(str(ssp), stop_time=0.02, step_size=1e-3, parameter_set=hosts.fmpy_parameter_set(ssp))
    out, err = capfd.readouterr()
    assert str(info.value) == "fmi2DoStep failed with status 2 (discard)."
    assert "beyond" not in out + err and "plant" not in out + err, (out + err)[-2000:]
