"""Every "without X" claim of docs/hosts.md's requirements table, run with X removed, and the
FastController's once-per-step warning in the hosts that jitter the step (issue 23).

- a C host (tests/c_host/host.c) and the `ecos` tool, each started with the environment
  `spacerobot host-env` prints minus one variable: what the table says happens, happens;
- debug logging off: the FMU's message does not reach the host's logger (fmpy as the host);
- `spacerobot ecos` and ecospy leave no temporary folder behind (orchestrator/hosts.py);
- fmpy.simulate_fmu and libcosim pass a 1 ms step that varies by an ulp from their time
  arithmetic: the FastController's too-large-step warning still fires once per instance
  (the pythonfmu FMU, fmus/fast_controller_fmu.py, and the native one, fmus/native/models/fast_controller.c).

Each host runs in a child process: a crash there fails a test, not the session.
"""
import importlib.util
import os
import subprocess
import sys
import textwrap

import pytest

from orchestrator import hosts
# the compiled C host and the unzipped plant, as tests/test_external_hosts.py makes them
from tests.test_external_hosts import c_host, plant_unzipped, run_c_host  # noqa: F401  (fixtures)

# The hosts are started with the system's PATH: without PYTHONHOME the embedded interpreter takes
# the prefix of the first `python3` on PATH, which is what the PYTHONHOME claims are about.
SYSTEM_PATH = "/usr/bin:/bin"
BASE_ENV = {"PATH": SYSTEM_PATH}


def _without(env, name):
    env = dict(env, **BASE_ENV)
    env.pop(name, None)
    return env


def _other_python_first_on_path():
    """Skip unless the first python3 on SYSTEM_PATH is another Python than the FMUs' (Debian's)."""
    import shutil
    exe = shutil.which("python3", path=SYSTEM_PATH)
    if exe is None:
        pytest.skip(f"not applicable: no python3 on {SYSTEM_PATH}")
    prefix = subprocess.run([exe, "-c", "import sys; print(sys.base_prefix)"], capture_output=True, text=True).stdout
    if prefix.strip() == sys.base_prefix:
        pytest.skip(f"not applicable: {exe} is the FMUs' own Python")


# ------------------------------------------------------------------------- a C host
# variable removed -> (exit status, text in its stderr); docs/hosts.md's table
C_HOST_WITHOUT = {
    "PYTHONHOME": (1, "ModuleNotFoundError"),      # Debian's python3 first on PATH: its stdlib, wrong
    "PYTHONPATH": (1, "No module named 'numpy'"),
    "LD_PRELOAD": (1, "undefined symbol: _Py"),
}


@pytest.mark.parametrize("name", list(C_HOST_WITHOUT))
def test_c_host_without_each_variable(c_host, plant_unzipped, fmu_dir, name):  # noqa: F811
    from fmpy import read_model_description
    if name == "PYTHONHOME":
        _other_python_first_on_path()
    md = read_model_description(str(fmu_dir / "SpaceRobotPlant.fmu"))
    status, message = C_HOST_WITHOUT[name]
    res = run_c_host(c_host, plant_unzipped, md, env=_without(hosts.host_environment(), name), n_steps=2)
    assert res.returncode == status, (res.returncode, res.stderr[-2000:])
    assert message in res.stderr, res.stderr[-2000:]
    if name != "LD_PRELOAD":
        assert "fmi2Instantiate failed" in res.stderr, res.stderr[-2000:]


def test_c_host_without_pythonhome_and_no_python_on_path_runs(c_host, plant_unzipped, fmu_dir, tmp_path):  # noqa: F811
    """With no python3 on PATH the interpreter finds its prefix from libpython's own folder."""
    from fmpy import read_model_description
    md = read_model_description(str(fmu_dir / "SpaceRobotPlant.fmu"))
    env = dict(_without(hosts.host_environment(), "PYTHONHOME"), PATH=str(tmp_path))
    res = run_c_host(c_host, plant_unzipped, md, env=env, n_steps=2)
    assert res.returncode == 0 and len(res.stdout.splitlines()) == 3, res.stderr[-2000:]


def test_c_host_with_a_wrong_pythonhome_dies_naming_it(c_host, plant_unzipped, fmu_dir, tmp_path):  # noqa: F811
    from fmpy import read_model_description
    md = read_model_description(str(fmu_dir / "SpaceRobotPlant.fmu"))
    env = dict(hosts.host_environment(), PYTHONHOME=str(tmp_path), **BASE_ENV)
    res = run_c_host(c_host, plant_unzipped, md, env=env, n_steps=2)
    assert res.returncode != 0 and f"PYTHONHOME = '{tmp_path}'" in res.stderr, res.stderr[-2000:]
    assert "No module named 'encodings'" in res.stderr


# ------------------------------------------------------------------------- the ecos tool
needs_ecos = pytest.mark.skipif(importlib.util.find_spec("ecospy") is None,
                                reason="ecospy not installed (pip install -e '.[external]')")
# variable removed -> (exit status, text in its output; "" means it prints nothing at all)
ECOS_WITHOUT = {
    "PYTHONHOME": (-11, ""),
    "PYTHONPATH": (-11, ""),
    "LD_PRELOAD": (-11, ""),
    "LD_LIBRARY_PATH": (127, "libtbb.so.12: cannot open shared object file"),
}


def _ecos(env, target, cwd):
    argv, _ = hosts.ecos_command()
    return subprocess.run(argv + ["simulate", "--path", str(target), "--stepSize", "0.001", "--stopTime", "0.0101",
                                  "--noCsv"], env=env, cwd=cwd, capture_output=True, text=True, timeout=300)


@needs_ecos
@pytest.mark.parametrize("name", list(ECOS_WITHOUT))
def test_ecos_tool_without_each_variable(fmu_dir, tmp_path, name):
    _, env = hosts.ecos_command()
    if name == "PYTHONHOME":
        _other_python_first_on_path()
    status, message = ECOS_WITHOUT[name]
    res = _ecos(_without(env, name), fmu_dir / "Reference.fmu", tmp_path)
    out = res.stdout + res.stderr
    assert res.returncode == status, (res.returncode, out[-2000:])
    assert (out == "") if message == "" else (message in out), out[-2000:]


@needs_ecos
def test_ecos_tool_with_the_whole_environment_runs(fmu_dir, tmp_path):
    _, env = hosts.ecos_command()
    res = _ecos(dict(env, **BASE_ENV), fmu_dir / "Reference.fmu", tmp_path)
    assert res.returncode == 0 and "100% complete" in res.stdout + res.stderr, (res.stdout + res.stderr)[-2000:]


@needs_ecos
def test_spacerobot_ecos_runs_an_ssp_and_leaves_no_temporary_folder(ssp_dir, tmp_path):
    """`spacerobot ecos ...` needs no environment of its own (it sets what ecos needs) and
    removes the 4.7 MB folder Ecos unpacks the SSP into (left in TMPDIR by ecos itself)."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))
    for name in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH", "LD_LIBRARY_PATH"):
        env.pop(name, None)
    spacerobot = [sys.executable, "-m", "orchestrator.cli"]
    res = subprocess.run(spacerobot + ["ecos", "simulate", "--path", str(ssp_dir / "practical_wAFA.ssp"),
                                       "--stepSize", "0.001", "--stopTime", "0.0101", "--parameterSet",
                                       "practical_wAFA"], env=env, cwd=tmp_path, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, (res.stdout + res.stderr)[-2000:]
    assert len((tmp_path / "practical_wAFA.csv").read_text().splitlines()) == 12    # t = 0 and 11 steps
    assert list(tmp.iterdir()) == []


@needs_ecos
def test_ecospy_leaves_no_temporary_folder(ssp_dir, tmp_path):
    """ecospy in a Python process, loaded through import_ecospy() (docs/hosts.md): the SSP's
    unpacked copy is removed at exit; Python's own tempfile folder is not changed."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    code = textwrap.dedent(f"""
        import tempfile
        from orchestrator.hosts import import_ecospy
        EcosSimulation = import_ecospy().EcosSimulation
        sim = EcosSimulation(step_size=1e-3, ssp_path={str(ssp_dir / "practical_wAFA.ssp")!r})
        sim.init(parameter_set="practical_wAFA")
        sim.step(3)
        sim.terminate(); sim.free()
        print(tempfile.gettempdir())
    """)
    res = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, TMPDIR=str(tmp)), cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().splitlines()[-1] == str(tmp)
    assert list(tmp.iterdir()) == []


# ------------------------------------------------------------------------- debug logging
_LOGGING = textwrap.dedent(r"""
    import sys, fmpy
    messages = []
    fmpy.simulate_fmu(sys.argv[1], stop_time=0.002, output_interval=1e-3, start_values={"l1": -1.0},
                      debug_logging=sys.argv[2] == "on", logger=lambda c, i, s, cat, m: messages.append(m.decode()))
    print(repr(messages))
""")


@pytest.mark.parametrize("logging", ["on", "off"])
def test_fmu_messages_need_debug_logging(fmu_dir, logging):
    res = subprocess.run([sys.executable, "-c", _LOGGING, str(fmu_dir / "SpaceRobotPlant.fmu"), logging],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    messages = res.stdout.strip().splitlines()[-1]
    if logging == "on":
        assert "initialization rejected: l1=-1.0: must be > 0" in messages, messages
    else:
        assert messages == "[]"


# ------------------------------------------------------------------------- the warning, once
# The FastController at its defaults (continuous LQR, largest held step 0.25 ms) alone for 500
# steps of 1 ms with zero inputs, in fmpy.simulate_fmu and in libcosim: both compute the step
# from their time arithmetic, one ulp off 1 ms at some steps; prints the number of warnings.
_ONCE = textwrap.dedent(r"""
    import sys
    host, path = sys.argv[1], sys.argv[2]
    if host == "fmpy":
        import fmpy
        messages = []
        fmpy.simulate_fmu(path, stop_time=0.5, output_interval=1e-3, debug_logging=True,
                          logger=lambda c, i, s, cat, m: messages.append(m.decode()))
        print(sum("is beyond" in m for m in messages))
    else:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimSlave import CosimLocalSlave
        ex = CosimExecution.from_step_size(step_size=1_000_000)
        ex.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name="fast"))
        assert ex.step(500)
        print("steps done")
""")


@pytest.fixture(scope="module")
def fast_controllers(fmu_dir, tmp_path_factory):
    """{kind: FastController.fmu}: the pythonfmu one and, with a C compiler, the native one."""
    from fmus import native_build
    from plant import native
    out = {"pythonfmu": fmu_dir / "FastController.fmu"}
    if native.find_compiler() is not None:
        nat = tmp_path_factory.mktemp("native_fast")
        out["native"] = native_build.build_native(nat, ["FastController"], pythonfmu_dir=fmu_dir)["FastController"]
    return out


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
@pytest.mark.parametrize("host,module", [("fmpy", "fmpy"), ("libcosim", "libcosimpy")])
def test_fast_controller_warns_once_per_step_in_jittering_hosts(fast_controllers, host, module, kind):
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} not installed (pip install -e '.[external]')")
    if kind not in fast_controllers:
        pytest.skip("no C compiler found (set CC, or install cc/gcc/clang)")
    res = subprocess.run([sys.executable, "-c", _ONCE, host, str(fast_controllers[kind])],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    if host == "fmpy":
        count = int(res.stdout.strip().splitlines()[-1])
    else:       # libcosim prints its log, our FMUs' messages included, to stdout
        count = (res.stdout + res.stderr).count("communication step 0.001 s at t=")
    assert count == 1, res.stdout[-3000:]


@needs_ecos
def test_ecos_tool_without_debug_logging_shows_no_fmu_message(ssp_dir, tmp_path):
    """docs/hosts.md: without `--debugLogging -l debug` the ecos tool shows none of our
    messages, and exits 0 although the plant refuses every step from t = 0.007 (the paper loop
    at 1 ms); tests/test_external_hosts.py shows the messages with them."""
    res = subprocess.run([sys.executable, "-m", "orchestrator.cli", "ecos", "simulate", "--path",
                          str(ssp_dir / "paper_wAFA.ssp"), "--stepSize", "0.001", "--stopTime", "0.0201",
                          "--parameterSet", "paper_wAFA", "--noCsv"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-2000:]
    assert "100% complete" in out and "is beyond" not in out and "small-deflection" not in out, out[-2000:]


@needs_ecos
def test_ecos_wrapper_passes_leading_options_to_ecos():
    """`spacerobot ecos --help` is ecos's help, not ours (argparse's REMAINDER would have read
    the leading option as ours: "unrecognized arguments: --help")."""
    res = subprocess.run([sys.executable, "-m", "orchestrator.cli", "ecos", "--help"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and "Usage:" in res.stdout and "SUBCOMMAND" in res.stdout, res.stdout + res.stderr
