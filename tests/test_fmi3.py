"""The FMI 3.0 co-simulation FMUs (issue 20): the five native models through the second generic
wrapper (fmus/native/fmi3/fmi3Functions.c, on the shared fmus/native/common/core.c), their model
description generated from the pythonfmu FMU's (fmus/native_build.py `fmi3_model_description`),
driven by fmpy's FMU3Slave in our master (orchestrator/fmu.py).

Tolerances: an FMI 3.0 run against the native FMI 2.0 run of the same scenario, 1e-12 of each
variable's range (the issue's figure): the same C model files, compiled with the same flags, do
the arithmetic; only the wrapper differs, so bitwise equality is expected (measured: bitwise).
The validation kit's own 1e-9 of range (orchestrator/validation/tolerances.py) for
`spacerobot validate`. Replays of a saved state: bitwise (the state holds every double)."""
from __future__ import annotations

import ctypes
import shutil
import struct
import zipfile
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description

from fmus import native_build
from orchestrator import runs, scenarios, validation
from orchestrator.fmu import Fmu, read_fmu
from orchestrator.validation import interface
from plant import native
from tests.test_external_hosts import ECOS_COMPARED, needs_ecos, needs_libcosim, run_ecos
from tests.test_validation import run_cli

MODELS = tuple(native_build.MODELS)
OK, WARNING, DISCARD, ERROR = range(4)
H = 1e-3


def _fmi3_xml(fmu_dir, model, tmp_path):
    """The FMI 3.0 model description of `model` from its pythonfmu FMU, as a file fmpy reads."""
    with zipfile.ZipFile(fmu_dir / f"{model}.fmu") as z:
        xml2 = z.read("modelDescription.xml")
    path = tmp_path / f"{model}.xml"
    path.write_bytes(native_build.fmi3_model_description(xml2, model, "{token}"))
    return xml2, path


@pytest.mark.parametrize("model", MODELS)
def test_fmi3_model_description_is_the_pythonfmu_ones_in_fmi3_terms(fmu_dir, tmp_path, model):
    """Every variable with the same name, value reference, description, causality, variability,
    initial, start and unit, typed Float64 / Int32 / Boolean; the same units, default experiment,
    outputs and initial unknowns with the same dependencies (FMI 2.0 indices -> value
    references); one independent variable `time` beyond the last value reference; the validation
    kit's interface identical."""
    xml2, path = _fmi3_xml(fmu_dir, model, tmp_path)
    a, b = ET.fromstring(xml2), ET.fromstring(path.read_bytes())
    assert b.get("fmiVersion") == "3.0" and b.get("instantiationToken") == "{token}"
    for key in ("modelName", "description", "author", "license", "variableNamingConvention"):
        assert a.get(key) == b.get(key), key
    va, vb = list(a.find("ModelVariables")), list(b.find("ModelVariables"))
    assert len(vb) == len(va) + 1
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
    for x, y in zip(va, vb):
        (typed,) = list(x)
        assert y.tag == types[typed.tag], x.get("name")
        assert {**x.attrib, **typed.attrib} == y.attrib, x.get("name")
    assert vb[-1].tag == "Float64" and vb[-1].get("causality") == "independent" and vb[-1].get("name") == "time"
    assert int(vb[-1].get("valueReference")) == len(va)
    assert ET.tostring(a.find("UnitDefinitions")) == ET.tostring(b.find("UnitDefinitions"))
    assert a.find("DefaultExperiment").attrib == b.find("DefaultExperiment").attrib
    vr = {str(i + 1): x.get("valueReference") for i, x in enumerate(va)}
    for group, tag in (("Outputs", "Output"), ("InitialUnknowns", "InitialUnknown")):
        want = [(vr[u.get("index")], [vr[d] for d in u.get("dependencies", "").split()])
                for u in a.find("ModelStructure").find(group)]
        got = [(u.get("valueReference"), u.get("dependencies", "").split()) for u in b.find("ModelStructure").iter(tag)]
        assert got == want and got, (model, tag)
    cs = b.find("CoSimulation").attrib
    assert cs["modelIdentifier"] == model and cs["canGetAndSetFMUState"] == cs["canSerializeFMUState"] == "true"
    assert cs["hasEventMode"] == "false" and cs["needsExecutionTool"] == "false"
    md2, md3 = read_model_description(str(fmu_dir / f"{model}.fmu")), read_model_description(str(path))
    assert interface(md3) == {**interface(md2), "fmiVersion": "3.0"}


def test_build_description_lists_what_the_binary_is_compiled_from(fmu_dir, tmp_path):
    """sources/buildDescription.xml (FMI 3.0; schema-validated by fmpy) and the FMI 2.0 model
    description's SourceFiles name exactly the C files of the compile command, all shipped."""
    from fmpy.model_description import read_build_description
    for model in MODELS:
        with zipfile.ZipFile(fmu_dir / f"{model}.fmu") as z:
            xml2 = z.read("modelDescription.xml")
        for fmi in ("2.0", "3.0"):
            members = dict(native_build.source_members(model, xml2, "", fmi))
            if fmi == "3.0":
                path = tmp_path / f"{model}_buildDescription.xml"
                path.write_bytes(members["sources/buildDescription.xml"])
                (config,) = read_build_description(str(path), validate=True)
                assert config.modelIdentifier == model
            else:
                cosim = ET.fromstring(native_build.native_model_description(xml2, model, "")).find("CoSimulation")
                path = tmp_path / f"{model}.xml"
                path.write_bytes(native_build.native_model_description(xml2, model, "x"))
                config = read_model_description(str(path)).buildConfigurations[0]
                assert [f.get("name") for f in cosim.find("SourceFiles")] == config.sourceFileSets[0].sourceFiles
            (files,) = config.sourceFileSets
            cmd = native_build._compile_command("cc", model, "x", fmi)
            assert files.sourceFiles == [f for f in cmd if f.endswith(".c")] == native_build.source_files(model, fmi)
            assert all(f"sources/{f}" in members for f in files.sourceFiles), (model, fmi)


# ------------------------------------------------------------------ the built FMUs
@pytest.fixture(scope="module")
def build(native_builds):
    """The session's build folder (tests/conftest.py `native_builds`)."""
    return native_builds


@pytest.mark.slow
def test_fmi3_fmus_pass_fmpy_validate_and_carry_their_sources(build):
    from fmpy.validation import validate_fmu
    for model in MODELS:
        path = build / "fmus" / "fmi3" / f"{model}.fmu"
        assert validate_fmu(str(path)) == [], model
        assert read_fmu(path).fmiVersion == "3.0"
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            cs = ET.fromstring(z.read("modelDescription.xml")).find("CoSimulation").attrib
        assert cs["canGetAndSetFMUState"] == cs["canSerializeFMUState"] == "true"
        assert f"binaries/x86_64-linux/{model}.so" in names and "sources/buildDescription.xml" in names
        assert {f"sources/{f}" for f in native_build.source_files(model, "3.0")} <= names


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_spacerobot_validate_passes_on_the_fmi3_fmu_with_its_kit(build, capsys, model):
    path = build / "fmus" / "fmi3" / f"{model}.fmu"
    assert native_build.kit_members(path) == native_build.kit_members(build / "fmus" / f"{model}.fmu")
    code, out = run_cli(["validate", str(path)], capsys)
    assert code == 0, out
    assert out.splitlines()[-1].startswith(f"PASS: {model}: ") and "fmpy validate clean" in out.splitlines()[-1]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_wAFA", "practical_wAFA"])
def test_fmi3_run_equals_the_native_fmi2_run(build, name):
    """`spacerobot run --fmus fmi3` against `--fmus native`: 0.5 s, every recorded variable."""
    got = {kind: runs.run_scenario(name, stop_time=0.5, build_dir=build, progress=False, quiet=True, fmus=kind,
                                   check_stability=False) for kind in ("native", "fmi3")}
    a, b = got["native"], got["fmi3"]
    assert a.names == b.names and np.array_equal(a.time, b.time) and a.time[-1] == pytest.approx(0.5)
    va, vb = np.asarray(a.values), np.asarray(b.values)
    span = np.ptp(va, axis=0)
    rel = np.abs(va - vb).max(axis=0) / np.where(span > 0, span, 1.0)
    print(f"{name}: {len(a.names)} variables, worst |fmi3 - native| / range {rel.max():.3g}, "
          f"bitwise {np.array_equal(va, vb)}")
    assert rel.max() <= 1e-12, dict(zip(a.names, rel))
    assert np.ptp(va[:, [a.names.index(f"plant.q{i}") for i in range(3)]], axis=0).max() > 1e-3   # it moved


@pytest.mark.slow
def test_cli_runs_a_scenario_on_the_fmi3_fmus(build, capsys, tmp_path):
    code, _ = run_cli(["--build-dir", str(build), "run", "practical_wAFA", "--fmus", "fmi3", "--no-build",
                       "--stop-time", "0.05", "--quiet", "--out", str(tmp_path)], capsys)
    assert code == 0 and (tmp_path / "practical_wAFA.csv").is_file()
    spec = scenarios.load("practical_wAFA", build / "ssp", fmus="fmi3")
    for path in spec.components.values():
        assert read_fmu(path).fmiVersion == "3.0"


@pytest.mark.slow
def test_fmpy_simulate_fmu_runs_the_fmi3_plant_like_the_fmi2_one(build):
    """fmpy's own driver (its FMI 3.0 code path, not ours): the FMI 3.0 plant over 0.1 s at 1 ms
    equals the FMI 2.0 native plant bitwise."""
    import fmpy
    got = {kind: fmpy.simulate_fmu(str(build / "fmus" / kind / "SpaceRobotPlant.fmu"), stop_time=0.1, step_size=H,
                                   output_interval=H, start_values={"tau1": 1.0})
           for kind in ("native", "fmi3")}
    a, b = got["native"], got["fmi3"]
    assert a.dtype.names == b.dtype.names and len(a) == len(b) == 101
    assert all(np.array_equal(a[n], b[n]) for n in a.dtype.names)
    assert np.ptp(b["q1"]) > 0


def _serialize(f):
    s = f.get_state()
    data = bytes(f.slave.serializeFMUState(s)) if f.fmi == "3.0" else bytes(f.slave.serializeFMUstate(s))
    f.free_state(s)
    return data


def _run_plant(path, n, name="plant"):
    f = Fmu(path, name).instantiate()
    f.initialize({})
    for k in range(n):
        f.set(["tau0", "tau1", "tau2"], [1.0, -0.5, 0.25])
        assert f.raw_do_step(f.component, k * H, H, 1) == OK, f.messages
    return f


@pytest.mark.slow
def test_fmi3_state_has_the_fmi2_layout_and_replays_exactly(build):
    """The serialized state of the FMI 3.0 plant after 20 steps is the FMI 2.0 one's byte for byte
    but the instantiation token (the GUID field); restoring it replays the next steps bitwise;
    a damaged one is refused naming the field."""
    f3 = _run_plant(build / "fmus" / "fmi3" / "SpaceRobotPlant.fmu", 20)
    f2 = _run_plant(build / "fmus" / "native" / "SpaceRobotPlant.fmu", 20)
    try:
        s3, s2 = _serialize(f3), _serialize(f2)
        assert s3[:8] == b"SRFMUST1"
        def field(text):                                          # a text field: u32 length, bytes
            return struct.pack("<I", len(text)) + text.encode()
        assert s3 == s2.replace(field(f2.md.guid), field(f3.md.guid)) and field(f3.md.guid) in s3
        first = []
        for k in range(20, 30):
            f3.set(["tau0", "tau1", "tau2"], [1.0, -0.5, 0.25])
            assert f3.raw_do_step(f3.component, k * H, H, 1) == OK
            first.append(list(f3.get()))
        state = f3.slave.deserializeFMUState(s3)
        f3.set_state(state)
        f3.free_state(state)
        again = []
        for k in range(20, 30):
            f3.set(["tau0", "tau1", "tau2"], [1.0, -0.5, 0.25])
            assert f3.raw_do_step(f3.component, k * H, H, 1) == OK
            again.append(list(f3.get()))
        assert first == again and first[0] != first[-1]
        state = ctypes.c_void_p()
        buf = ctypes.cast((ctypes.c_char * len(s2)).from_buffer_copy(s2), ctypes.POINTER(ctypes.c_ubyte))
        # the FMI 2.0 FMU's state: the same layout, another GUID
        assert f3.slave._functions["fmi3DeserializeFMUState"](f3.component, buf, len(s2), ctypes.byref(state)) == ERROR
        assert "fmi3DeserializeFMUState refused: field guid: " in f3.messages[-1][1]
    finally:
        f3.free()
        f2.free()


@pytest.mark.slow
def test_fmi3_refusals_name_the_call_in_fmi3_terms(build):
    path = build / "fmus" / "fmi3" / "DeadZoneActuator.fmu"
    f = Fmu(path, "act").instantiate()
    try:
        f.initialize({})
        fn = f.slave._functions
        vr = (ctypes.c_uint * 1)(f.vr["b_r1"])
        value = (ctypes.c_double * 1)(3.0)
        assert fn["fmi3SetFloat64"](f.component, vr, 1, value, 1) == ERROR
        assert f.messages[-1][1] == ("act: b_r1 not set to 3.0 in step mode: b_r1 is a fixed parameter, set only "
                                     "before fmi3ExitInitializationMode (FMI 3.0); it keeps 5.0")
        assert fn["fmi3GetFloat64"](f.component, vr, 1, value, 2) == ERROR
        assert "nValues=2 for 1 value references" in f.messages[-1][1]
        time_vr = (ctypes.c_uint * 1)(len(f.vars) - 1)
        assert f.slave.getFloat64([len(f.vars) - 1]) == [0.0]
        assert f.raw_do_step(f.component, 0.0, H, 1) == OK and f.slave.getFloat64([len(f.vars) - 1]) == [H]
        assert fn["fmi3SetFloat64"](f.component, time_vr, 1, value, 1) == ERROR
        assert "time not set: it is the independent variable" in f.messages[-1][1]
        assert fn["fmi3EnterEventMode"](f.component) == ERROR and "hasEventMode is false" in f.messages[-1][1]
        assert f.raw_do_step(f.component, H, -1.0, 1) == DISCARD
        assert "communication step size -1.0 at t=0.001: must be > 0 and finite" in f.messages[-1][1]
    finally:
        f.free()
    g = Fmu(path, "wrong")
    g.slave.guid = "{not-this-fmu}"
    with pytest.raises(Exception, match="Failed to instantiate"):
        g.instantiate()
    assert "instantiationToken {not-this-fmu} does not match this FMU's" in g.messages[-1][1]
    g.free()


@pytest.mark.slow
@needs_ecos
def test_ecos_runs_the_fmi3_ssp_like_our_jacobi_master(build):
    """Ecos (fmi4c) loads FMI 3.0: the FMI 3.0 SSP at 1 ms over 0.3 s equals our Jacobi master on it
    bitwise, as for the FMI 2.0 native SSP (tests/test_native_hosts.py)."""
    from orchestrator.master import CoSimulation
    name, h, T = "practical_wAFA", 1e-3, 0.3
    n = int(round(T / h))
    spec = scenarios.load(name, build / "ssp", fmus="fmi3")
    ec = run_ecos(build / "ssp" / "fmi3" / f"{name}.ssp", h, n, [e for e, _ in ECOS_COMPARED], {}, name)
    ours = CoSimulation(spec, h, T, algorithm="jacobi", record=[r for _, r in ECOS_COMPARED], quiet=True).run().values[1:]
    got = np.array(ec["values"])
    assert got.shape == ours.shape == (n, len(ECOS_COMPARED))
    assert np.array_equal(got, ours), np.abs(got - ours).max(axis=0)


@pytest.mark.slow
@needs_libcosim
def test_libcosim_does_not_load_fmi3(build):
    """libcosim 0.0.6 (libcosimpy) reads FMI 1.0 and 2.0 only: docs/hosts.md says so (if this
    fails, libcosim has learnt FMI 3.0: test it like tests/test_native_hosts.py and say so there)."""
    import subprocess
    import sys
    code = ("from libcosimpy.CosimExecution import CosimExecution\n"
            "from libcosimpy._internal import get_last_error_message\n"
            "try:\n    CosimExecution.from_ssp_file(%r, step_size=1000000)\n"
            "except AssertionError:\n    print('ERROR:', get_last_error_message())\n"
            % str(build / "ssp" / "fmi3" / "practical_wAFA.ssp"))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert "ERROR: Unsupported feature: Unsupported FMI version for FMU" in res.stdout, res.stdout[-2000:]


@pytest.mark.slow
def test_fmi3_c_host_clean_under_valgrind(build, tmp_path):
    """The FMI 3.0 wrapper's C host (tests/c_host_win/host3.c, compiled with gcc) runs every FMI 3.0
    FMU under valgrind with an empty environment: instantiate, initialize, 20 steps, the state
    get/set/serialize round trip, terminate, free; no error, no leak of any kind."""
    import subprocess
    from tests.test_native_fmus import _unzip
    from tests.test_windows_binaries import HOSTS, _compile_host, _host_args
    if shutil.which("valgrind") is None or shutil.which("gcc") is None:
        pytest.skip("valgrind or gcc not installed")
    host = _compile_host("gcc", HOSTS["3.0"], tmp_path / "host3", False)
    valgrind = ["env", "-i", shutil.which("valgrind"), "-q", "--error-exitcode=9", "--leak-check=full",
                "--errors-for-leak-kinds=definite,indirect,possible"]
    for model in MODELS:
        path = build / "fmus" / "fmi3" / f"{model}.fmu"
        folder = _unzip(path, tmp_path / model)
        res = subprocess.run(valgrind + [str(host), str(folder), *_host_args(read_fmu(path), 20)],
                             capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, (model, res.stderr[-3000:])
        assert "both replays equal the run bitwise" in res.stderr, (model, res.stderr[-2000:])
        assert "lost" not in res.stderr and "Invalid" not in res.stderr, (model, res.stderr[-3000:])
