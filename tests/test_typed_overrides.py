"""Parameters are applied as given or refused, SSP files are read safely (issue 16, items 3, 5, 6).

One typed check (orchestrator/overrides.py `check_value`) stands between every parameter value and
an FMU: `--set` of run, compare, stable-step and validate, a sweep spec, an SSP parameter
binding. Real: a finite number; Integer: exactly an integer within 32 bits; Boolean: true,
false, 1 or 0. The value stored (and recorded in a run's JSON) is the typed value the FMU gets.
The plant refuses a substep fraction whose substep rate exceeds its limit and a parameter so
large that its matrices overflow, naming the parameter. An SSP's FMUs come from the archive
only, are unpacked into a private temporary folder within a size limit; `validate` needs a
reference column for every output; `--scheduler` at a service that is not Dask fails within
its timeout; a spec that is not UTF-8 is named.
"""
import gc
import json
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestrator import stability, validation
from orchestrator import sweeps as sweep
from orchestrator.sweeps.engine import probe_scheduler
from orchestrator.results import Results
from orchestrator.system import SystemSpecError, check_value, read_ssp, typed_value

REPO = Path(__file__).resolve().parent.parent
BAD_OVERRIDES = [
    ("reference.profile=0.7", "reference.profile is an Integer: 0.7 is not an integer"),
    ("slow_controller.use_approximator=0.5", "slow_controller.use_approximator is a Boolean: 0.5 is not true, "
                                             "false, 1 or 0"),
    ("plant.l1=true", "plant.l1 is a Real: 'true' is not a number"),
    ("slow_controller.n_rules=4294967301", "slow_controller.n_rules is an Integer: 4294967301 is beyond the 32-bit "
                                           "Integer range [-2147483648, 2147483647]"),
]


def cli(build_dir: Path, *argv, timeout=120, env=None):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", "--build-dir", str(build_dir), *map(str, argv)],
                          capture_output=True, text=True, timeout=timeout, cwd=build_dir, env=env)


def last_line(r) -> str:
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    return lines[-1] if lines else ""


@pytest.fixture(scope="module")
def build_dir(ssp_dir, tmp_path_factory):
    """A --build-dir holding the fixture-built SSPs (the commands run with --no-build)."""
    out = tmp_path_factory.mktemp("typed-build")
    (out / "ssp").symlink_to(ssp_dir, target_is_directory=True)
    return out


# ------------------------------------------------------------------------------ the one check
@pytest.mark.parametrize("value,kind,expected", [
    ("1.5", "Real", 1.5), (2, "real", 2.0), ("-1e-3", "Real", -1e-3),
    ("4", "Integer", 4), ("1.0", "Integer", 1), (4.0, "integer", 4), ("1e3", "Integer", 1000),
    ("-2147483648", "Integer", -2 ** 31), ("2147483647", "Integer", 2 ** 31 - 1), ("1", "Enumeration", 1),
    ("true", "Boolean", True), ("FALSE", "Boolean", False), ("1", "Boolean", True), ("0", "Boolean", False),
    (True, "boolean", True), (0, "boolean", False),
])
def test_accepted_values_are_typed(value, kind, expected):
    got = typed_value(value, kind)
    assert got == expected and type(got) is type(expected)


@pytest.mark.parametrize("value,kind,why", [
    ("abc", "Real", "'abc' is not a number"), ("true", "Real", "'true' is not a number"),
    (True, "real", "true is not a number"), ("nan", "Real", "nan is not finite"), ("-inf", "Real", "-inf is not finite"),
    (10 ** 400, "real", "is not finite"),
    ("0.7", "Integer", "0.7 is not an integer"), ("1.5", "Integer", "1.5 is not an integer"),
    (1.5, "integer", "1.5 is not an integer"), ("true", "Integer", "'true' is not a number"),
    (True, "integer", "true is not a number"), ("4294967301", "Integer", "4294967301 is beyond the 32-bit"),
    ("2147483648", "Integer", "beyond the 32-bit"), ("inf", "Integer", "inf is not an integer"),
    ("abc", "Integer", "'abc' is not a number"),
    ("0.5", "Boolean", "0.5 is not true, false, 1 or 0"), ("yes", "Boolean", "'yes' is not true, false, 1 or 0"),
    ("2", "Boolean", "2 is not true, false, 1 or 0"), (1.0, "boolean", "1.0 is not true, false, 1 or 0"),
    ("", "Boolean", "is not true, false, 1 or 0"),
])
def test_refused_values_say_why(value, kind, why):
    with pytest.raises(SystemSpecError, match=re.escape(why)):
        typed_value(value, kind)
    with pytest.raises(SystemSpecError, match=r"^inst\.var is an? (Real|Integer|Boolean): "):
        check_value("inst", "var", value, kind)


# ------------------------------------------------------------------------------ item 3: every command
@pytest.mark.parametrize("override,message", BAD_OVERRIDES)
def test_run_refuses_a_value_of_the_wrong_type(build_dir, tmp_path, override, message):
    r = cli(build_dir, "run", "practical_wAFA", "--no-build", "--quiet", "--stop-time", "0.002", "--out", tmp_path,
            "--set", override)
    assert r.returncode == 1, r.stderr
    assert last_line(r) == f"error: override {override!r}: {message}"
    assert "Traceback" not in r.stderr and not list(tmp_path.iterdir())      # refused before the run


def test_compare_refuses_a_value_of_the_wrong_type(build_dir, tmp_path):
    override, message = BAD_OVERRIDES[0]
    r = cli(build_dir, "compare", "--family", "practical", "--no-build", "--quiet", "--stop-time", "0.002",
            "--out", tmp_path, "--set", override)
    assert r.returncode != 0 and last_line(r) == f"error: override {override!r}: {message}", r.stderr


@pytest.mark.parametrize("override,message", BAD_OVERRIDES)
def test_stable_step_refuses_a_value_of_the_wrong_type(override, message):
    with pytest.raises(SystemSpecError, match=re.escape(f"override {override!r}: {message}")):
        stability.stable_step("practical_wAFA", overrides=[override])


@pytest.mark.parametrize("override,message", BAD_OVERRIDES)
def test_sweep_refuses_a_value_of_the_wrong_type(override, message):
    key, value = override.split("=")
    v = {"true": True}.get(value) or (int(value) if value.isdigit() else float(value))
    message = message.replace("'true'", "true")          # TOML's true, not the text 'true'
    with pytest.raises(sweep.SweepSpecError, match=re.escape(f"[grid] {key!r} = {v!r}: {message}")):
        sweep.parse_spec({"scenario": "practical_wAFA", "grid": {key: [v]}})


def test_sweep_stores_the_typed_values():
    spec = sweep.parse_spec({"scenario": "practical_wAFA", "set": {"slow_controller.n_rules": 4.0},
                             "grid": {"slow_controller.use_approximator": [1, 0], "actuator.b_r1": [3]}})
    assert spec.fixed == {"slow_controller.n_rules": 4} and type(spec.fixed["slow_controller.n_rules"]) is int
    assert spec.grid["slow_controller.use_approximator"] == [True, False]
    assert type(spec.grid["actuator.b_r1"][0]) is float


@pytest.mark.parametrize("assignment,message", [
    ("l1=true", "SpaceRobotPlant.l1 is a Real: 'true' is not a number"),
    ("compiled_kernels=0.5", "SpaceRobotPlant.compiled_kernels is a Boolean: 0.5 is not true, false, 1 or 0"),
])
def test_validate_refuses_a_value_of_the_wrong_type(fmu_dir, assignment, message):
    md = validation.read_fmu(fmu_dir / "SpaceRobotPlant.fmu")
    with pytest.raises(ValueError, match=re.escape(f"--set {assignment!r}: {message}")):
        validation.parse_parameters(md, [assignment])
    assert validation.parse_parameters(md, ["compiled_kernels=0", "l1=2"]) == {"compiled_kernels": False, "l1": 2.0}


def test_the_json_records_the_typed_values_applied(build_dir, tmp_path):
    r = cli(build_dir, "run", "practical_wAFA", "--no-build", "--quiet", "--stop-time", "0.002", "--out", tmp_path,
            "--set", "slow_controller.n_rules=4.0", "--set", "slow_controller.use_approximator=0",
            "--set", "plant.l1=2", "--set", "reference.profile=1")
    assert r.returncode == 0, r.stderr
    params = json.loads((tmp_path / "practical_wAFA.json").read_text())["parameters"]
    assert params["slow_controller"]["n_rules"] == 4 and type(params["slow_controller"]["n_rules"]) is int
    assert params["slow_controller"]["use_approximator"] is False
    assert params["reference"]["profile"] == 1 and type(params["reference"]["profile"]) is int
    for inst in ("plant", "slow_controller", "fast_controller"):     # plant.l1 sets every copy
        assert params[inst]["l1"] == 2.0 and type(params[inst]["l1"]) is float


def test_a_substep_fraction_beyond_the_substep_limit_is_refused(build_dir, tmp_path):
    """1e-300 is inside (0, 1], but its substep count overflowed the kernel's C int to 0 and the
    plant never moved (exit 0). Now the plant refuses it at initialization, naming it."""
    r = cli(build_dir, "run", "practical_wAFA", "--no-build", "--quiet", "--stop-time", "0.002", "--out", tmp_path,
            "--set", "plant.substep_fraction=1e-300")
    assert r.returncode == 1
    assert re.fullmatch(r"error: plant: initialization failed: plant: initialization rejected: substep_fraction=1e-300: "
                        r"needs 2\.\d+e\+302 RK4 substeps per simulated second .*more than the limit 1e\+07 "
                        r"\(plant/setup\.py MAX_SUBSTEP_RATE\)", last_line(r)), r.stderr
    assert json.loads((tmp_path / "practical_wAFA.json").read_text())["error"]


def test_the_substep_limit_in_the_pure_models_and_per_step():
    from orchestrator import loop
    from plant.fmu_parameters import ParameterError
    from plant.integrator import MAX_SUBSTEPS
    from plant.setup import MAX_SUBSTEP_RATE
    c = loop.components({})
    fraction = c.integrator.omega_max / MAX_SUBSTEP_RATE           # exactly at the limit: accepted
    assert loop.components({"plant": {"substep_fraction": fraction * 1.001}}).integrator.substeps(1.0) <= MAX_SUBSTEP_RATE
    with pytest.raises(ParameterError, match=r"^plant: substep_fraction=.*more than the limit"):
        loop.components({"plant": {"substep_fraction": fraction / 1.01}})
    # a communication step whose count would not fit the kernel's C int
    with pytest.raises(ValueError, match=r"communication step .* more than the kernel's 2147483647"):
        c.integrator.substeps(c.integrator.h_max * (MAX_SUBSTEPS + 10.0))
    # a sweep point with it is failed, not ok
    row = sweep.evaluate({"kind": "monolithic", "scenario": "practical_wAFA", "code": sweep.worker_code_version(),
                          "overrides": ["plant.substep_fraction=1e-300"], "stop_time": 0.01, "window": [0, 0.01],
                          "output_interval": 1e-3})
    assert row["status"] == "failed" and "substep_fraction=1e-300" in row["error"]


def test_a_plant_parameter_that_overflows_the_model_names_itself(build_dir, tmp_path):
    """plant.l1=1e300 gave RuntimeWarnings with temporary paths and 'array must not contain
    infs or NaNs'; now one line naming l1 and no warning."""
    r = cli(build_dir, "run", "practical_wAFA", "--no-build", "--quiet", "--stop-time", "0.002", "--out", tmp_path,
            "--set", "plant.l1=1e300")
    assert r.returncode == 1
    assert last_line(r) == ("error: plant: initialization failed: plant: initialization rejected: l1=1e+300: must be "
                            "at most 1e+12 (plant/parameters.py MAGNITUDE_LIMIT: beyond, the model's matrices overflow)")
    assert "RuntimeWarning" not in r.stderr and "Traceback" not in r.stderr
    r = cli(build_dir, "stable-step", "practical_wAFA", "--set", "plant.l1=1e-300")
    assert r.returncode == 1 and last_line(r).startswith("error: plant: l1=1e-300: must be at least 1e-12"), r.stderr


# ------------------------------------------------------------------------------ SSP files
def rewrite_ssp(src: Path, out: Path, *replacements, extra=()) -> Path:
    """A copy of the SSP `src` with text replacements in its SSD and extra (name, bytes) members."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "SystemStructure.ssd":
                text = data.decode()
                for old, new in replacements:
                    assert old in text, old
                    text = text.replace(old, new)
                data = text.encode()
            zout.writestr(info.filename, data)
        for name, data in extra:
            zout.writestr(name, data)
    return out


BOOL = '<ssv:Parameter name="use_approximator"><ssv:Boolean value="true"/></ssv:Parameter>'


@pytest.mark.parametrize("binding,message", [
    ('<ssv:Parameter name="use_approximator"><ssv:Boolean value="yes"/></ssv:Parameter>',
     "slow_controller.use_approximator is a Boolean: 'yes' is not true, false, 1 or 0"),
    ('<ssv:Parameter name="use_approximator"><ssv:Boolean value="0.5"/></ssv:Parameter>',
     "slow_controller.use_approximator is a Boolean: 0.5 is not true, false, 1 or 0"),
    ('<ssv:Parameter name="use_approximator"><ssv:Boolean value="true"/></ssv:Parameter>'
     '<ssv:Parameter name="c1"><ssv:Real value="abc"/></ssv:Parameter>',
     "slow_controller.c1 is a Real: 'abc' is not a number"),
    ('<ssv:Parameter name="use_approximator"><ssv:Boolean value="true"/></ssv:Parameter>'
     '<ssv:Parameter name="n_rules"><ssv:Integer value="1.5"/></ssv:Parameter>',
     "slow_controller.n_rules is an Integer: 1.5 is not an integer"),
])
def test_an_ssp_value_of_the_wrong_type_is_refused_naming_it(ssp_dir, tmp_path, binding, message):
    ssp = rewrite_ssp(ssp_dir / "practical_wAFA.ssp", tmp_path / "bad.ssp", (BOOL, binding))
    with pytest.raises(SystemSpecError) as err:
        read_ssp(ssp)
    assert str(err.value) == f"SSP file {ssp}: parameter binding {message}"


def test_ssp_values_are_typed(ssp_dir, tmp_path):
    ssp = rewrite_ssp(ssp_dir / "practical_wAFA.ssp", tmp_path / "ok.ssp",
                      (BOOL, '<ssv:Parameter name="use_approximator"><ssv:Boolean value="0"/></ssv:Parameter>'
                             '<ssv:Parameter name="n_rules"><ssv:Integer value="4"/></ssv:Parameter>'))
    p = read_ssp(ssp).parameters["slow_controller"]
    assert p["use_approximator"] is False and p["n_rules"] == 4 and type(p["n_rules"]) is int
    assert type(read_ssp(ssp_dir / "practical_wAFA.ssp").parameters["plant"]["hub_inertia1"]) is float


@pytest.mark.parametrize("source", ["../../x.fmu", "resources/../../x.fmu", "ABSOLUTE", "file:///tmp/x.fmu"])
def test_a_component_source_outside_the_archive_is_refused(ssp_dir, fmu_dir, tmp_path, source):
    outside = tmp_path / "x.fmu"                  # a real FMU on disk that must not be used
    shutil.copy(fmu_dir / "Reference.fmu", outside)
    source = str(outside) if source == "ABSOLUTE" else source
    (tmp_path / "a" / "b").mkdir(parents=True)
    ssp = rewrite_ssp(ssp_dir / "practical_wAFA.ssp", tmp_path / "a" / "b" / "evil.ssp",
                      ('source="resources/Reference.fmu"', f'source="{source}"'),
                      extra=[(source.lstrip("/"), b"not an FMU")])
    with pytest.raises(SystemSpecError) as err:
        read_ssp(ssp)
    assert str(err.value) == (f"component reference: source {source!r} is outside {ssp}: only FMUs inside the "
                              f"archive are used (e.g. resources/Model.fmu)")


def test_ssp_fmus_are_unpacked_privately_and_removed(ssp_dir, tmp_path):
    """Not next to the .ssp (read-only folder), a new folder per read, removed with the spec."""
    folder = tmp_path / "ro"
    folder.mkdir()
    ssp = folder / "practical_wAFA.ssp"
    shutil.copy(ssp_dir / "practical_wAFA.ssp", ssp)
    folder.chmod(0o555)
    try:
        a, b = read_ssp(ssp), read_ssp(ssp)
        assert sorted(p.name for p in folder.iterdir()) == ["practical_wAFA.ssp"]
        da, db = a.unpacked.folder, b.unpacked.folder
        assert da != db and da.name.startswith("spacerobot-ssp-") and da.parent == Path(
            __import__("tempfile").gettempdir())
        assert all(Path(p).is_file() and Path(p).is_relative_to(da) for p in a.components.values())
        from orchestrator.master import CoSimulation
        r = CoSimulation(a, 1e-3, 0.002, quiet=True).run()            # runs from the read-only folder
        assert len(r.time) == 3
        copy = __import__("dataclasses").replace(a, parameters={})     # a copy keeps the folder alive
        del a, r
        gc.collect()
        assert da.is_dir()
        del copy, b
        gc.collect()
        assert not da.exists() and not db.exists()
        assert sorted(p.name for p in folder.iterdir()) == ["practical_wAFA.ssp"]
    finally:
        folder.chmod(0o755)


def test_ssp_fmus_are_removed_at_exit(ssp_dir):
    code = ("import sys; from orchestrator.system import read_ssp; s = read_ssp(sys.argv[1]); "
            "print(s.unpacked.folder)")
    r = subprocess.run([sys.executable, "-c", code, str(ssp_dir / "paper_wAFA.ssp")], capture_output=True, text=True,
                       cwd=REPO, timeout=60)
    assert r.returncode == 0, r.stderr
    assert not Path(r.stdout.strip()).exists()


def test_an_ssp_beyond_the_size_limit_is_refused_before_unpacking(ssp_dir, tmp_path, monkeypatch):
    ssp = ssp_dir / "practical_wAFA.ssp"
    with zipfile.ZipFile(ssp) as zf:
        total = sum(i.file_size for i in zf.infolist())
    made = []
    import tempfile
    real = tempfile.mkdtemp
    monkeypatch.setattr(tempfile, "mkdtemp", lambda *a, **k: made.append(1) or real(*a, **k))
    monkeypatch.setenv("SPACEROBOT_SSP_MAX_BYTES", str(total - 1))
    with pytest.raises(SystemSpecError) as err:
        read_ssp(ssp)
    assert str(err.value) == (f"SSP file {ssp}: its members unpack to {total} bytes, more than the limit of "
                              f"{total - 1} bytes (set SPACEROBOT_SSP_MAX_BYTES to allow more)")
    assert not made
    monkeypatch.setenv("SPACEROBOT_SSP_MAX_BYTES", str(total))
    assert read_ssp(ssp).components
    with pytest.raises(SystemSpecError, match="more than the limit of 1000 bytes"):
        read_ssp(ssp, max_bytes=1000)
    monkeypatch.setenv("SPACEROBOT_SSP_MAX_BYTES", "lots")
    with pytest.raises(SystemSpecError, match=r"SPACEROBOT_SSP_MAX_BYTES='lots': must be a number of bytes > 0"):
        read_ssp(ssp)
    # a zip bomb: 300 MiB of zeros in a 300 KB member, refused at the default limit
    bomb = rewrite_ssp(ssp, tmp_path / "bomb.ssp", extra=[("resources/zeros.bin", bytes(300 * 2 ** 20))])
    monkeypatch.delenv("SPACEROBOT_SSP_MAX_BYTES")
    assert bomb.stat().st_size < 20 * 2 ** 20
    with pytest.raises(SystemSpecError, match=r"more than the limit of 268435456 bytes"):
        read_ssp(bomb)


# ------------------------------------------------------------------------------ validate's reference
@pytest.fixture(scope="module")
def actuator_reference(fmu_dir, tmp_path_factory):
    """A DeadZoneActuator (direct feedthrough) and a reference made on 20 rows of inputs."""
    path = fmu_dir / "DeadZoneActuator.fmu"
    md = validation.read_fmu(path)
    names = [v.name for v in md.modelVariables if v.causality == "input"]
    t = validation.grid(19)
    inputs = Results(names, t, np.sin(np.outer(t * 300, np.arange(1, len(names) + 1))) * 10)
    ref = validation.make_reference(path, md, inputs, "test signal", {}, {"git": "test"})
    assert ref.after_step is not None
    return path, ref


def _write(ref, folder: Path, drop_file=None, drop_column=None) -> Path:
    folder.mkdir()
    for name, text in ref.files().items():
        if name == drop_file:
            continue
        if drop_column and name == drop_column[0]:
            lines = text.splitlines()
            k = lines[0].split(",").index(drop_column[1])
            text = "\n".join(",".join(c for i, c in enumerate(line.split(",")) if i != k) for line in lines) + "\n"
        (folder / name).write_text(text)
    return folder


def test_validate_passes_the_complete_reference(actuator_reference, tmp_path):
    path, ref = actuator_reference
    report = validation.validate(path, reference_dir=_write(ref, tmp_path / "ref"), out=None)
    assert report.passed, report.lines
    assert "reference files: every output in each" in report.lines


@pytest.mark.parametrize("drop,message", [
    ({"drop_column": ("DeadZoneActuator_ref.csv", "tau1")}, "DeadZoneActuator_ref.csv has no column for the output(s) tau1"),
    ({"drop_column": ("DeadZoneActuator_ref_after_step.csv", "tau2")},
     "DeadZoneActuator_ref_after_step.csv has no column for the output(s) tau2"),
    ({"drop_file": "DeadZoneActuator_ref_after_step.csv"}, "DeadZoneActuator_ref_after_step.csv is missing"),
])
def test_validate_fails_a_reference_without_every_output(actuator_reference, tmp_path, drop, message):
    path, ref = actuator_reference
    report = validation.validate(path, reference_dir=_write(ref, tmp_path / "ref", **drop), out=None)
    assert not report.passed
    assert report.lines[-1].startswith("FAIL: DeadZoneActuator: " + message), report.lines[-1]


# ------------------------------------------------------------------------------ --scheduler
class FakeService:
    """A local TCP service that is not Dask: it sends garbage, or accepts and says nothing."""

    def __init__(self, mode: str):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.mode, self.conns = mode, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            if self.mode == "garbage":
                try:
                    c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" + b"\xff" * 64)
                except OSError:
                    pass

    def close(self):
        for c in self.conns:
            c.close()
        self.sock.close()


@pytest.mark.parametrize("mode,message", [
    ("garbage", r"it does not speak Dask's protocol \(its first message declares \d+ bytes; a Dask handshake has "
                r"at most 65536\)"),
    ("silent", r"no Dask handshake within 2 s \(is it a Dask scheduler\?\)"),
])
def test_a_scheduler_that_is_not_dask_is_one_error_within_the_timeout(mode, message):
    service = FakeService(mode)
    try:
        t0 = time.monotonic()
        with pytest.raises(sweep.SweepEngineError) as err:
            with sweep.connect(scheduler=service.address, timeout="2s"):
                pass
        assert time.monotonic() - t0 < 4.0           # 2 s of timeout, 2 s of slack for a busy machine
        assert re.fullmatch(f"cannot reach the Dask scheduler at {re.escape(service.address)}: {message}",
                            str(err.value)), str(err.value)
    finally:
        service.close()


@pytest.mark.slow
def test_the_sweep_command_stops_at_a_garbage_service_within_its_default_timeout(tmp_path):
    service = FakeService("garbage")
    spec = tmp_path / "s.toml"
    spec.write_text('scenario = "practical_wAFA"\nkind = "monolithic"\nstop_time = 0.01\nwindow = [0.0, 0.01]\n'
                    '[grid]\n"actuator.b_r1" = [1.0]\n')
    try:
        t0 = time.monotonic()
        r = cli(tmp_path, "sweep", spec, "--no-build", "--out", tmp_path / "out", "--scheduler", service.address,
                timeout=60)
        assert time.monotonic() - t0 < 15
        assert r.returncode == 1 and last_line(r).startswith(f"error: cannot reach the Dask scheduler at "
                                                            f"{service.address}: it does not speak Dask's protocol")
        assert "Traceback" not in r.stderr
    finally:
        service.close()


def test_a_real_dask_scheduler_passes_the_probe():
    from distributed import LocalCluster
    with LocalCluster(n_workers=0, processes=True, dashboard_address=":0") as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        probe_scheduler(cluster.scheduler_address, 5.0)
        with sweep.connect(scheduler=cluster.scheduler_address, timeout="5s") as client:
            assert client.scheduler_info()["address"] == cluster.scheduler_address


# ------------------------------------------------------------------------------ a sweep spec that is not UTF-8
def test_a_spec_that_is_not_utf8_is_named(tmp_path):
    spec = tmp_path / "latin1.toml"
    text = 'scenario = "practical_wAFA"\ndescription = "café"\n'
    spec.write_bytes(text.encode("latin-1"))
    message = f"{spec}: not valid TOML: not UTF-8 text (byte 0xe9 at offset {text.index('é')})"
    with pytest.raises(sweep.SweepSpecError) as err:
        sweep.load_spec(spec)
    assert str(err.value) == message
    r = cli(tmp_path, "sweep", spec, "--no-build")
    assert r.returncode == 1 and last_line(r) == f"error: {message}", r.stderr
