"""The native FMUs (fmus/native/, built by fmus/native_build.py) against the pythonfmu FMUs of the
same models: Reference and DeadZoneActuator.

Tolerances: the native FMUs compute the same IEEE operations in the same order as the Python
FMUs (the dead zone is the very kernel the pythonfmu FMU calls, controllers/kernel.c; the
quintic is Reference.at term by term with C pow as Python's float **, -ffp-contract=off), so
results are compared for equality (0.0); the validation kit applies its own 1e-9-of-range
tolerance. Messages are compared as texts: the native FMU says what the pythonfmu FMU says;
only the status differs where pythonfmu can only say fmi2Fatal (the native FMU: fmi2Error).
"""
from __future__ import annotations

import ctypes
import math
import re
import shutil
import subprocess
import threading
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from fmus import native_build
from orchestrator.fmu import Fmu, read_fmu
from plant import native

pytestmark = pytest.mark.fmu          # (they build their own FMUs: the two pythonfmu ones and the native ones)

REPO = Path(__file__).resolve().parent.parent
MODELS = ("Reference", "DeadZoneActuator")
OK, WARNING, DISCARD, ERROR, FATAL = range(5)
H = 1e-3


@pytest.fixture(scope="module")
def built(native_builds):
    """(the pythonfmu FMUs, the native FMI 2.0 FMUs made from them): the session's build
    (tests/conftest.py `native_builds`; fmpy validate ran on every native FMU there)."""
    return native_builds / "fmus", native_builds / "fmus" / "native"


def dz_inputs(k):
    """tau_c0..2, tau_f0..2 at step k: every region of Eq. 21, slowly (no chatter)."""
    t = k * H
    return [20 * math.sin(3 * t), 12 * math.sin(5 * t + 1), -9 * math.cos(4 * t), 0.5 * math.sin(7 * t), math.cos(t),
            -2 * math.sin(2 * t)]


def run(path, params=None, n=200, inputs=dz_inputs, name="x"):
    """Outputs at every communication point (inputs set first), and the messages."""
    f = Fmu(path, name).instantiate()
    try:
        f.initialize(params or {})
        rows = []
        for k in range(n + 1):
            if f.inputs:
                f.set(f.inputs, inputs(k))
            rows.append(f.get())
            if k < n:
                assert f.fmi2DoStep(f.component, k * H, H, 1) == OK, f.messages
        return np.array(rows), f.messages
    finally:
        f.free()


def test_fmpy_validate_passes(built):
    from fmpy.validation import validate_fmu
    _, nat = built
    for model in MODELS:
        assert validate_fmu(str(nat / f"{model}.fmu")) == [], model


def _typed(sv):
    (typed,) = [c for c in sv if c.tag in ("Real", "Integer", "Boolean", "String", "Enumeration")]
    return typed


def assert_same_model_description(py_fmu, nat_fmu, model):
    """Every variable's name, value reference, causality, variability, initial, description,
    type, start and unit; the units, log categories, default experiment and model structure
    (dependencies) identical; of the header only GUID and generation tool differ, of
    CoSimulation only the capability flags (the modelIdentifier is the same: a drop-in)."""
    a = ET.fromstring(zipfile.ZipFile(py_fmu).read("modelDescription.xml"))
    b = ET.fromstring(zipfile.ZipFile(nat_fmu).read("modelDescription.xml"))
    va, vb = list(a.find("ModelVariables")), list(b.find("ModelVariables"))
    assert len(va) == len(vb) > 0
    for x, y in zip(va, vb):
        assert x.attrib == y.attrib, x.get("name")
        tx, ty = _typed(x), _typed(y)
        assert (tx.tag, tx.attrib) == (ty.tag, ty.attrib), x.get("name")
    for tag in ("UnitDefinitions", "LogCategories", "DefaultExperiment", "ModelStructure"):
        assert ET.tostring(a.find(tag)) == ET.tostring(b.find(tag)), tag
    assert {k: v for k, v in a.attrib.items() if k not in ("guid", "generationTool")} == \
           {k: v for k, v in b.attrib.items() if k not in ("guid", "generationTool")}
    assert a.get("guid") != b.get("guid")
    ca, cb = a.find("CoSimulation").attrib, b.find("CoSimulation").attrib
    assert ca["modelIdentifier"] == cb["modelIdentifier"] == model
    assert cb["needsExecutionTool"] == "false" and cb["canNotUseMemoryManagementFunctions"] == "false"
    assert cb["canGetAndSetFMUstate"] == cb["canSerializeFMUstate"] == "true"
    # the validation kit's view of the interface: equal
    from orchestrator.validation import interface
    assert interface(read_fmu(py_fmu)) == interface(read_fmu(nat_fmu))


def test_model_description_is_the_pythonfmu_ones_field_by_field(built):
    py, nat = built
    for model in MODELS:
        assert_same_model_description(py / f"{model}.fmu", nat / f"{model}.fmu", model)


def test_generated_header_holds_every_variable_at_its_value_reference(built):
    _, nat = built
    for model in MODELS:
        z = zipfile.ZipFile(nat / f"{model}.fmu")
        header = z.read(f"sources/config/{model}_config.h").decode()
        md = read_fmu(nat / f"{model}.fmu")
        assert f'#define SR_GUID "{md.guid}"' in header
        rows = re.findall(r'\{"(\w+)", SR_(\w+), SR_(\w+), ([^}]+)\}, /\* (\d+) \*/', header)
        assert [(n, int(vr)) for n, *_, vr in rows] == [(v.name, v.valueReference) for v in md.modelVariables]
        for (name, type_, causality, start, _), v in zip(rows, md.modelVariables):
            assert type_ == v.type.upper() and causality == v.causality.upper()
            want = 0.0 if v.start is None else (1.0 if v.start == "true" else 0.0 if v.start == "false"
                                                else float(v.start))
            assert float(start) == want, name


def test_same_outputs_as_pythonfmu(built):
    """Our driver, 200 steps: Reference quintic (and the set-point), dead zone in both
    arrangements and at non-default widths: equal to the pythonfmu FMU's (0.0)."""
    py, nat = built
    cases = [("Reference", {}), ("Reference", {"profile": 1, "duration": 0.15, "q_start1": -0.3}),
             ("DeadZoneActuator", {}), ("DeadZoneActuator", {"arrangement": 0, "b_l2": -2.5, "m_r1": 1.7})]
    for model, params in cases:
        a, ma = run(nat / f"{model}.fmu", params)
        b, mb = run(py / f"{model}.fmu", params)
        assert a.shape == b.shape and np.ptp(a) > 0
        assert np.array_equal(a, b), (model, params, np.abs(a - b).max())
        assert ma == mb == []


def test_chatter_warning_and_initialization_mode_outputs_as_pythonfmu(built):
    """A torque flipping every step: the same warning, once (fmus/dead_zone_fmu.py's watch);
    outputs read in initialization mode follow the parameters set there; invalid ones give the
    same warning and leave the outputs at their start."""
    flip = lambda k: [0.0, 20.0 if k % 2 else -20.0, 0.0, 0.0, 0.0, 0.0]
    a, ma = run(built[1] / "DeadZoneActuator.fmu", n=40, inputs=flip)
    b, mb = run(built[0] / "DeadZoneActuator.fmu", n=40, inputs=flip)
    assert np.array_equal(a, b) and ma == mb and len(ma) == 1 and ma[0][0] == WARNING
    assert ma[0][1].startswith("x: tau1 flips every communication step (20 steps in a row, last change -30 N m, t=0.02)")

    def preview(f):
        f.enter_initialization()
        f.set_parameters({"profile": 1, "duration": 0.5, "q_start0": 0.25})
        first = list(f.get())
        f.set_parameters({"duration": -1.0})
        second = list(f.get())
        return first, second
    (sn, mn), (sp, mp) = _both(built, "Reference", preview)
    assert sn == sp and sn[0][0] == 0.25
    assert mn == mp[:1] == [(WARNING, "inst: outputs not computable yet: duration=-1.0: must be finite and > 0")]


def test_fmpy_simulate_fmu_runs_them(built):
    from fmpy import simulate_fmu
    py, nat = built
    t = np.arange(301) * H
    signals = np.array([(tk, *dz_inputs(k)) for k, tk in enumerate(t)],
                       dtype=[("time", float)] + [(n, float) for n in
                                                  ("tau_c0", "tau_c1", "tau_c2", "tau_f0", "tau_f1", "tau_f2")])
    for model, kwargs in (("Reference", {"start_values": {"profile": 1, "duration": 0.2}}),
                          ("DeadZoneActuator", {"input": signals})):
        res = [simulate_fmu(str(d / f"{model}.fmu"), stop_time=0.3, output_interval=H, step_size=H, **kwargs)
               for d in (nat, py)]
        names = [n for n in res[0].dtype.names if n != "time"]
        a = np.array([res[0][n] for n in names])
        b = np.array([res[1][n] for n in names])
        assert a.shape == b.shape and a.shape[1] == 301
        assert np.array_equal(a, b), model


def test_validate_against_the_pythonfmu_reference(built, tmp_path):
    """`spacerobot validate`'s check (orchestrator/validation) of each native FMU against a
    reference made by the validation kit from the pythonfmu FMU (its numpy path) on the kit's
    inputs: the dead zone's designed sweep of every region of Eq. 21 after 200 rows of our own."""
    from orchestrator.results import Results
    from orchestrator.validation import check, dead_zone_sweep, grid, make_reference
    py, nat = built
    for model in MODELS:
        md = read_fmu(py / f"{model}.fmu")
        if model == "Reference":
            inputs = Results([], grid(300), np.zeros((301, 0)))
        else:
            names = [v.name for v in md.modelVariables if v.causality == "input"]
            sweep = dead_zone_sweep(md, 200)
            own = np.array([dz_inputs(k) for k in range(200)])
            inputs = Results(names, np.concatenate([grid(199), sweep.time]), np.vstack([own, sweep.values]))
        ref = make_reference(py / f"{model}.fmu", md, inputs, "test", {}, {"test": True})
        folder = tmp_path / model
        folder.mkdir()
        for name, text in ref.files().items():
            (folder / name).write_text(text)
        report = check(nat / f"{model}.fmu", reference_dir=folder)
        assert report.passed, model
        # the same through the command line
        res = subprocess.run([str(REPO / ".venv" / "bin" / "spacerobot"), "validate", str(nat / f"{model}.fmu"),
                              "--reference", str(folder)], capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stdout + res.stderr


# ------------------------------------------------------------------ refusals
def _statuses(path, script):
    """Run `script(f)` on an instance; returns (what it returned, the messages)."""
    f = Fmu(path, "inst").instantiate()
    try:
        out = script(f)
        return out, list(f.messages)
    finally:
        f.free()


def _both(built, model, script):
    py, nat = built
    return _statuses(nat / f"{model}.fmu", script), _statuses(py / f"{model}.fmu", script)


def _init(f, params=None):
    f.enter_initialization()
    f.set_parameters(params or {})
    f.slave.exitInitializationMode()


def _step(f, t=0.0, h=H):
    return f.fmi2DoStep(f.component, t, h, 1)


@pytest.mark.parametrize("model,params,reason", [
    ("DeadZoneActuator", {"b_l1": 1.0}, "b_l1=1.0: must be < 0 (left width, Eq. 21)"),
    ("DeadZoneActuator", {"m_r2": -0.5}, "m_r2=-0.5: must be > 0 (slope, Eq. 21)"),
    # Python's repr of the value, in C (fmi2Functions.c sr_repr)
    ("DeadZoneActuator", {"b_l2": 1e-05}, "b_l2=1e-05: must be < 0 (left width, Eq. 21)"),
    ("DeadZoneActuator", {"b_l1": -0.0}, "b_l1=-0.0: must be < 0 (left width, Eq. 21)"),
    ("DeadZoneActuator", {"b_l1": 1e16}, "b_l1=1e+16: must be < 0 (left width, Eq. 21)"),
    ("DeadZoneActuator", {"b_l1": 123456789012345.6}, "b_l1=123456789012345.6: must be < 0 (left width, Eq. 21)"),
    ("DeadZoneActuator", {"m_l1": -2.5e-300}, "m_l1=-2.5e-300: must be > 0 (slope, Eq. 21)"),
    ("DeadZoneActuator", {"b_r2": -0.1}, "b_r2=-0.1: must be > 0 (right width, Eq. 21)"),
    ("DeadZoneActuator", {"b_r2": -0.0001}, "b_r2=-0.0001: must be > 0 (right width, Eq. 21)"),
    ("DeadZoneActuator", {"b_r1": math.inf}, "b_r1=inf: must be finite"),
    ("DeadZoneActuator", {"arrangement": 2}, "arrangement=2: must be 0 (slow_command) or 1 (joint_command)"),
    ("Reference", {"profile": 5}, "profile=5: must be 0 (constant) or 1 (quintic)"),
    ("Reference", {"duration": 0.0}, "duration=0.0: must be finite and > 0"),
    ("Reference", {"q_desired1": math.nan}, "q_desired1=nan: must be finite"),
])
def test_invalid_parameter_refused_as_pythonfmu_does(built, model, params, reason):
    def script(f):
        _init(f, params)
        return _step(f), _step(f)
    (sn, mn), (sp, mp) = _both(built, model, script)
    assert sn == sp == (DISCARD, DISCARD)
    texts = [t for s, t in mn if s >= ERROR]
    assert texts == [t for s, t in mp if s >= ERROR]
    assert texts[0] == f"inst: initialization rejected: {reason}"
    assert texts[1] == f"inst: doStep refused (initialization rejected: {reason})"


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_nonfinite_input_refused_where_used(built, value):
    def script(f):
        _init(f)
        f.set(f.inputs, [1.0, 7.0, -8.0, 0.0, 0.0, 0.0])
        good = list(f.get())
        f.set(["tau_c1"], [value])
        kept = list(f.get())                     # outputs keep their last finite values
        return good, kept, _step(f), _step(f, H)
    (sn, mn), (sp, mp) = _both(built, "DeadZoneActuator", script)
    assert sn == sp and sn[0] == sn[1] == [1.0, 2.0, -3.0] and sn[2:] == (DISCARD, DISCARD)
    assert mn == mp and mn[0] == (ERROR, f"inst: input tau_c1={value!r} at t=0.0: inputs must be finite")


@pytest.mark.parametrize("h", [0.0, -1e-3, math.inf, math.nan])
def test_bad_step_size_refused(built, h):
    def script(f):
        _init(f)
        return _step(f, 0.0, h), _step(f)
    for model in MODELS:
        (sn, mn), (sp, mp) = _both(built, model, script)
        assert sn == sp == (DISCARD, DISCARD)
        assert mn == mp
        assert mn[0][1] == f"inst: communication step size {h!r} at t=0.0: must be > 0 and finite"


def test_fixed_parameter_after_initialization_refused_naming_variable_and_phase(built):
    def script(f):
        _init(f)
        vr = (ctypes.c_uint * 1)(f.vr["b_l1"])
        st = f.fmi2SetReal(f.component, vr, 1, (ctypes.c_double * 1)(-1.0))
        after = f.get(["b_l1"])[0]
        integer = f.slave._functions["fmi2SetInteger"](f.component, (ctypes.c_uint * 1)(f.vr["arrangement"]), 1,
                                                       (ctypes.c_int * 1)(0))
        return st, after, integer, _step(f)
    (sn, mn), (sp, mp) = _both(built, "DeadZoneActuator", script)
    assert sn == (ERROR, -5.0, ERROR, OK) and sp == (FATAL, -5.0, FATAL, OK)
    want = ("inst: b_l1 not set to -1.0 in step mode: b_l1 is a fixed parameter, set only before "
            "fmi2ExitInitializationMode (FMI 2.0); it keeps -5.0")
    assert mn[0] == (ERROR, want) and mn[0] in mp
    assert mn[1] == (ERROR, want.replace("b_l1", "arrangement").replace("-1.0", "0").replace("-5.0", "1"))
    assert mn[1] in mp


def test_calls_in_the_wrong_phase_refused(built):
    def script(f):
        before = _step(f)                                        # before initialization
        f.enter_initialization()
        setup = f.slave._functions["fmi2SetupExperiment"](f.component, 0, 0.0, 0.0, 0, 0.0)
        f.slave.exitInitializationMode()
        f.slave.terminate()
        after = _step(f)
        out = f.fmi2SetReal(f.component, (ctypes.c_uint * 1)(f.vr["tau_c0"]), 1, (ctypes.c_double * 1)(1.0))
        return before, setup, after, out
    (sn, mn), (sp, mp) = _both(built, "DeadZoneActuator", script)
    assert sn == (DISCARD, ERROR, DISCARD, ERROR) and sp == (DISCARD, FATAL, DISCARD, FATAL)
    texts = [t for _, t in mn]
    assert texts[0] == ("inst: doStep refused in instantiated at t=0.0: fmi2DoStep is allowed only after "
                        "fmi2ExitInitializationMode and before fmi2Terminate (FMI 2.0)")
    assert texts[1] == ("inst: fmi2SetupExperiment refused in initialization mode: allowed only after "
                        "fmi2Instantiate (FMI 2.0)")
    assert texts[2].startswith("inst: doStep refused in terminated at t=0.0")
    assert texts[3] == ("inst: fmi2SetReal of tau_c0 refused in terminated: after fmi2Terminate only getters, "
                        "fmi2Reset and fmi2FreeInstance are allowed (FMI 2.0)")
    for t in texts:
        assert t in [x for _, x in mp], t


def test_output_cannot_be_set(built):
    def script(f):
        _init(f)
        return f.fmi2SetReal(f.component, (ctypes.c_uint * 1)(f.vr["tau0"]), 1, (ctypes.c_double * 1)(3.0))
    (sn, mn), (sp, mp) = _both(built, "DeadZoneActuator", script)
    assert (sn, sp) == (ERROR, FATAL)
    assert mn == [(ERROR, "inst: tau0 not set to 3.0: it is output (only parameters and inputs can be set)")]
    assert mn[0] in mp


def test_wrong_guid_refused_at_instantiate(built):
    _, nat = built
    md = read_fmu(nat / "Reference.fmu")
    md.guid = "{00000000-0000-0000-0000-000000000000}"
    f = Fmu(nat / "Reference.fmu", "inst", md=md)
    try:
        with pytest.raises(Exception):
            f.instantiate()
        assert "does not match this FMU's" in f.messages[0][1]
    finally:
        f.instantiated = False
        f.free()


# ------------------------------------------------------------------ FMU state
def _serialize(f):
    s = f.slave.getFMUstate()
    data = bytes(f.slave.serializeFMUstate(s))
    f.slave.freeFMUstate(s)
    return data


def _deserialize_status(f, data):
    state = ctypes.c_void_p()
    buf = (ctypes.c_char * len(data)).from_buffer_copy(data)
    st = f.slave._functions["fmi2DeSerializeFMUstate"](f.component, buf, len(data), ctypes.byref(state))
    if st == OK:
        f.slave.freeFMUstate(state)
    return st


def test_state_get_set_serialize_replays_exactly(built):
    _, nat = built
    for model in MODELS:
        f = Fmu(nat / f"{model}.fmu", "inst").instantiate()
        try:
            _init(f, {"profile": 1, "duration": 0.1} if model == "Reference" else {})
            for k in range(50):
                if f.inputs:
                    f.set(f.inputs, dz_inputs(k))
                _step(f, k * H)
            data = _serialize(f)
            first = []
            for k in range(50, 100):
                if f.inputs:
                    f.set(f.inputs, dz_inputs(k))
                first.append(list(f.get()))
                _step(f, k * H)
            state = f.slave.deSerializeFMUstate(data)
            f.slave.setFMUstate(state)
            f.slave.freeFMUstate(state)
            again = []
            for k in range(50, 100):
                if f.inputs:
                    f.set(f.inputs, dz_inputs(k))
                again.append(list(f.get()))
                _step(f, k * H)
            assert first == again and first[0] != first[-1], model
            assert data[:8] == b"SRFMUST1" and _serialize(f) != data
        finally:
            f.free()


def test_foreign_or_damaged_state_is_fmi2Error_naming_the_field(built):
    _, nat = built
    g = Fmu(nat / "Reference.fmu", "ref").instantiate()
    f = Fmu(nat / "DeadZoneActuator.fmu", "inst").instantiate()
    try:
        _init(g)
        _init(f)
        foreign, ours = _serialize(g), _serialize(f)
        n_before = len(f.messages)
        assert _deserialize_status(f, foreign) == ERROR
        assert "field modelIdentifier: Reference, this FMU's is DeadZoneActuator" in f.messages[-1][1]
        damaged = {
            "magic": b"X" + ours[1:],
            "version": ours[:8] + b"\x02" + ours[9:],
            "size": ours[:-1],
            "trailing": ours + b"\0",
        }
        for what, data in damaged.items():
            assert _deserialize_status(f, data) == ERROR, what
        texts = [t for _, t in f.messages[n_before:]]
        assert "field magic" in texts[1] and "field version: 2, this FMU's is 1" in texts[2]
        assert "ends after" in texts[3] and "size:" in texts[4]
        # a crafted state with an invalid parameter: refused, the instance unchanged
        import struct
        n = len(ours)
        n_vars, n_state = 19, 10
        at = n - 8 * (n_vars + n_state)         # v[0] (b_l1)
        crafted = ours[:at] + struct.pack("<d", 3.0) + ours[at + 8:]
        assert _deserialize_status(f, crafted) == ERROR
        assert f.messages[-1][1].endswith("the state's parameters are invalid: b_l1=3.0: must be < 0 "
                                          "(left width, Eq. 21)")
        assert _serialize(f) == ours
    finally:
        f.free()
        g.free()


# ------------------------------------------------------------------ independence, binaries, C host
def test_two_instances_in_two_threads_equal_sequential(built):
    """ctypes releases the GIL during each FMI call: the two instances really run at once."""
    _, nat = built
    path = nat / "DeadZoneActuator.fmu"
    n = 3000

    def job(out, scale):
        out.append(run(path, {"arrangement": 0}, n=n, inputs=lambda k: [scale * x for x in dz_inputs(k)],
                       name=f"i{scale}")[0])

    sequential = []
    job(sequential, 1.0)
    job(sequential, 2.0)
    parallel = [[], []]
    threads = [threading.Thread(target=job, args=(parallel[i], s)) for i, s in enumerate((1.0, 2.0))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert np.array_equal(parallel[0][0], sequential[0]) and np.array_equal(parallel[1][0], sequential[1])
    assert not np.array_equal(sequential[0], sequential[1])


def _unzip(path, folder):
    folder.mkdir()
    with zipfile.ZipFile(path) as z:
        z.extractall(folder)
    return folder


def test_binaries_need_only_libc_and_libm_and_export_only_fmi2(built, tmp_path):
    if shutil.which("readelf") is None:
        pytest.skip("readelf not installed")
    _, nat = built
    for model in MODELS:
        lib = _unzip(nat / f"{model}.fmu", tmp_path / model) / "binaries" / "linux64" / f"{model}.so"
        dyn = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True, check=True).stdout
        needed = sorted(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dyn))
        assert needed == ["libc.so.6", "libm.so.6"], needed
        syms = subprocess.run(["readelf", "--dyn-syms", "-W", str(lib)], capture_output=True, text=True,
                              check=True).stdout
        exported = {line.split()[-1] for line in syms.splitlines()
                    if " GLOBAL " in line and " UND " not in line and line.split()[-1].startswith(("fmi", "sr_"))}
        assert exported and all(s.startswith("fmi2") for s in exported), exported


def test_build_is_reproducible(built, tmp_path):
    py, nat = built
    again = native_build.build_model("DeadZoneActuator", py / "DeadZoneActuator.fmu", tmp_path)
    assert again.read_bytes() == (nat / "DeadZoneActuator.fmu").read_bytes()


@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    out = tmp_path_factory.mktemp("c_host") / "host"
    res = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-O1",
                          f"-I{REPO / 'fmus' / 'native' / 'include'}", "-o", str(out),
                          str(REPO / "tests" / "c_host" / "host.c"), "-ldl"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return out


def _host_args(host, folder, md, n):
    vr = {v.name: v.valueReference for v in md.modelVariables}
    if md.modelName == "Reference":
        params, inputs = f"i{vr['profile']}=1,{vr['duration']}=0.05", ""
        outputs = [n for n in vr if n.startswith(("qd", "dqd", "ddqd"))]
    else:
        params = f"{vr['b_l1']}=-4.0"
        inputs = ",".join(f"{vr[n]}={x!r}" for n, x in zip(("tau_c0", "tau_c1", "tau_c2", "tau_f0", "tau_f1", "tau_f2"),
                                                            (7.0, 3.5, -9.0, 0.5, 1.0, -2.0)))
        outputs = ["tau0", "tau1", "tau2"]
    return ([str(host), str(folder), md.coSimulation.modelIdentifier, md.guid, str(n), repr(H), params, inputs,
             ",".join(str(vr[o]) for o in outputs), "state"], outputs)


def test_c_host_with_an_empty_environment_runs_each_native_fmu(built, c_host, tmp_path):
    """env -i: no PYTHONHOME, no PATH, no libpython anywhere; instantiate, initialize, 100 steps,
    state get/set/serialize/deserialize with both replays equal, terminate, free; exit 0; the
    rows equal the pythonfmu FMU's through fmpy."""
    py, nat = built
    for model in MODELS:
        folder = _unzip(nat / f"{model}.fmu", tmp_path / model)
        md = read_fmu(nat / f"{model}.fmu")
        args, outputs = _host_args(c_host, folder, md, 100)
        res = subprocess.run(["env", "-i", *args], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
        assert "both replays equal the run bitwise" in res.stderr
        rows = np.array([[float(x) for x in line.split()] for line in res.stdout.splitlines()])
        if model == "Reference":
            params = {"profile": 1, "duration": 0.05}
            want, _ = run(py / f"{model}.fmu", params, n=100)
            md_py = read_fmu(py / f"{model}.fmu")
            order = [[v.name for v in md_py.modelVariables if v.causality == "output"].index(o) for o in outputs]
            want = want[:, order]
        else:
            want, _ = run(py / f"{model}.fmu", {"b_l1": -4.0}, n=100, inputs=lambda k: [7.0, 3.5, -9.0, 0.5, 1.0, -2.0])
        assert np.array_equal(rows[:, 1:], want), model
        assert np.array_equal(rows[:, 0], np.arange(101) * H)


@pytest.mark.slow
def test_c_host_clean_under_valgrind(built, c_host, tmp_path):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not installed")
    _, nat = built
    for model in MODELS:
        folder = _unzip(nat / f"{model}.fmu", tmp_path / model)
        args, _ = _host_args(c_host, folder, read_fmu(nat / f"{model}.fmu"), 20)
        valgrind = ["env", "-i", shutil.which("valgrind"), "-q", "--error-exitcode=9", "--leak-check=full",
                    "--errors-for-leak-kinds=definite,indirect,possible"]
        res = subprocess.run(valgrind + args, capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stderr
        assert "ERROR SUMMARY" not in res.stderr and "definitely lost" not in res.stderr
        if model == "DeadZoneActuator":     # the refusal paths: the host stops at the Discard (exit 1)
            for params, inputs, said in (("0=1.0", args[7], "initialization rejected: b_l1=1.0"),
                                         (args[6], "10=7.0,11=nan", "input tau_c1=nan at t=0.0")):
                res = subprocess.run(valgrind + args[:6] + [params, inputs] + args[8:], capture_output=True,
                                     text=True, timeout=300)
                assert res.returncode == 1 and said in res.stderr, res.stderr
                assert "lost" not in res.stderr and "Invalid" not in res.stderr, res.stderr
