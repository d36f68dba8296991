"""Bad input gets a clear error, never a crash of the host (issue 5).

Per FMU: non-finite inputs and step sizes give fmi2Discard from doStep with an error log that
names the variable and the time, and direct-feedthrough outputs never turn NaN; invalid
parameters are refused when initialization ends, naming the FMU parameter; a diverging
state is an error, not NaN. For the master and the CLI: each misconfiguration or failure is a
one-line error naming the culprit, with the partial results kept.

pythonfmu 0.7 turns a Python exception into fmi2Fatal and its handler used to leave the host's
heap corrupted (fmus/base.py, `_give_handler_references`); invalid parameters are therefore
refused by an error log, and the cases that end in fmi2Fatal or free many refused instances run
in a child process that also garbage-collects and counts the live slave objects, so a crash or
a leak fails the test instead of killing the test session.
"""
import json
import math
import re
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from orchestrator import scenarios
from orchestrator.master import CoSimulation, CoSimulationError
from orchestrator.system import Connection, SystemSpec, read_ssp
from plant import table1
from tests.fmu_runner import FmuDriver

REPO = Path(__file__).resolve().parent.parent
H = 1e-3
DISCARD, FATAL = 2, 4


LoggedFmu = FmuDriver      # the tests' one driver (tests/fmu_runner.py): messages kept


# valid, non-trivial inputs per FMU (names in the FMU's input order)
def valid_inputs(name):
    q, dq = list(table1.Q_INITIAL), [0.1, -0.2, 0.3]
    return {
        "SpaceRobotPlant": [1.0, -2.0, 0.5],
        "SlowController": q + dq + list(table1.Q_DESIRED) + [0.0, 0.0, 0.0],
        "FastController": q + [0.01, 0.0, -0.01, 0.0, 0.001] + dq + [0.1, 0, 0, 0, 0] + [5.0, -5.0, 2.0],
        "DeadZoneActuator": [1.0, 8.0, -9.0, 0.5, 0.5, -0.5],
    }[name]


WITH_INPUTS = ["SpaceRobotPlant", "SlowController", "FastController", "DeadZoneActuator"]
ALL_FMUS = WITH_INPUTS + ["Reference"]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("name", WITH_INPUTS)
def test_non_finite_input_is_discarded_naming_variable_and_time(fmu_dir, name, bad):
    """A non-finite input: outputs keep their last (finite) values, doStep returns Discard with
    an error naming the input and the time, every later doStep too; the instance can still be
    terminated and freed. (Caught when used, not at fmi2SetReal: an exception there would be
    fmi2Fatal, and a host may legally overwrite the value before the next doStep.)"""
    f = LoggedFmu(fmu_dir / f"{name}.fmu")
    try:
        f.initialize()
        f.set(f.inputs, valid_inputs(name))
        f.slave.doStep(0.0, H)
        good = f.get()
        victim = f.inputs[1]
        f.set([victim], [bad])
        after = f.get()                                   # direct feedthrough: computed on read
        assert np.all(np.isfinite(after)) and (name == "SpaceRobotPlant" or np.array_equal(after, good))
        with pytest.raises(FMICallException) as info:
            f.slave.doStep(H, H)
        assert info.value.status == DISCARD
        first = f"input {victim}={bad!r} at t=0.001: inputs must be finite"     # docs/robustness.md
        assert f"instance: {first}" in f.errors(), f.errors()
        for k in (2, 3):                                  # every later doStep: Discard, this message
            logged = len(f.messages)
            with pytest.raises(FMICallException) as info:
                f.slave.doStep(k * H, H)
            assert info.value.status == DISCARD
            assert [m for s, m in f.messages[logged:] if s >= 3] == \
                [f"instance: doStep after an earlier failure ({first})"], f.messages[logged:]
        assert np.all(np.isfinite(f.get()))
        f.slave.terminate()                               # raises unless fmi2OK
        f.slave.reset()                                   # fmi2Reset: usable again
        f.initialize()
        f.set(f.inputs, valid_inputs(name))
        f.slave.doStep(0.0, H)
        assert np.all(np.isfinite(f.get()))
    finally:
        f.free()


@pytest.mark.parametrize("name", ALL_FMUS)
def test_do_step_before_initialization_does_not_crash(fmu_dir, name):
    """Host misuse: fmi2DoStep right after fmi2Instantiate: fmi2Discard with the one-line
    refusal naming the phase (docs/robustness.md), never an exception into pythonfmu."""
    f = LoggedFmu(fmu_dir / f"{name}.fmu")
    try:
        with pytest.raises(FMICallException) as info:
            f.slave.doStep(0.0, H)
        assert info.value.status == DISCARD
        assert f.errors() == ["instance: doStep refused in instantiated at t=0.0: fmi2DoStep is allowed only after "
                              "fmi2ExitInitializationMode and before fmi2Terminate (FMI 2.0)"], f.errors()
    finally:
        f.free()


@pytest.mark.parametrize("step", [np.nan, -1e-3, 0.0, np.inf], ids=["nan", "negative", "zero", "inf"])
@pytest.mark.parametrize("name", ALL_FMUS)
def test_bad_step_size_is_discarded(fmu_dir, name, step):
    f = LoggedFmu(fmu_dir / f"{name}.fmu")
    try:
        f.initialize()
        if f.inputs:
            f.set(f.inputs, valid_inputs(name))
        with pytest.raises(FMICallException) as info:
            f.slave.doStep(0.0, step)
        assert info.value.status == DISCARD
        assert any("communication step size" in m and "t=0.0" in m for m in f.errors()), f.errors()
    finally:
        f.free()


_OVERFLOW_WARNINGS = [pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning"),
                      pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")]


@_OVERFLOW_WARNINGS[0]
@_OVERFLOW_WARNINGS[1]
@pytest.mark.parametrize("name,inputs,where", [
    ("SlowController", "huge_q", "output tau_c0"),
    ("FastController", "huge_all", "output tau_f0"),
    ("DeadZoneActuator", "overflow", "output tau0"),
])
def test_outputs_that_overflow_are_an_error_not_nan(fmu_dir, name, inputs, where):
    """Finite inputs far beyond any physical value overflow inside a controller: the output is
    refused (error naming it, with the time and the inputs), the last finite values are kept,
    and the next doStep is a Discard."""
    values = np.array(valid_inputs(name), float)
    if inputs == "huge_q":
        values[0] = 1e200
    elif inputs == "huge_all":
        values[:] = 1e200
    else:
        values[:] = 1e308
    f = LoggedFmu(fmu_dir / f"{name}.fmu")
    try:
        f.initialize()
        f.set(f.inputs, valid_inputs(name))
        good = f.get()
        f.set(f.inputs, values)
        got = f.get()
        assert np.array_equal(got, good), got
        assert any(where in m and "not finite" in m and "t=0.0" in m for m in f.errors()), f.errors()
        with pytest.raises(FMICallException) as info:
            f.slave.doStep(0.0, H)
        assert info.value.status == DISCARD
    finally:
        f.free()


@_OVERFLOW_WARNINGS[0]
@_OVERFLOW_WARNINGS[1]
def test_slow_controller_state_never_becomes_nan(fmu_dir):
    """The DSC state (v2d, W_hat, mu_hat): inputs that overflow it are refused (at the output
    read or at the update, whichever meets them first) and the state saved afterwards is still
    the last finite one."""
    from fmus.fmu_state import decode
    f = LoggedFmu(fmu_dir / "SlowController.fmu")
    try:
        f.initialize()
        f.set(f.inputs, valid_inputs("SlowController"))
        f.get()
        f.slave.doStep(0.0, H)
        before = decode(f.slave.serializeFMUstate(f.slave.getFMUstate())).fields["x"]
        big = np.array(valid_inputs("SlowController"), float)
        big[3] = 1e300                                   # dq0: v2~ and s2 overflow
        f.set(f.inputs, big)
        with pytest.raises(FMICallException):
            f.slave.doStep(H, H)
        assert any(("state" in m or "output" in m) and "not finite" in m for m in f.errors()), f.errors()
        after = decode(f.slave.serializeFMUstate(f.slave.getFMUstate())).fields["x"]
    finally:
        f.free()
    assert np.all(np.isfinite(before)) and np.array_equal(before, after)


@pytest.mark.parametrize("torque,pattern", [
    (2e3, r"(xi\d_\d|chi)=\S+ m at t=\S+: beyond the small-deflection bound"),
    # Within one step the blow-up is caught either by the Cholesky solve (the mass matrix is no
    # longer positive definite) or by the state check afterwards (NaN): which comes first
    # depends on the substep, both are one-line errors naming what diverged.
    (1e9, r"plant state diverged( between t=0.0 and t=0.001 \(mass matrix not positive definite.* "
          r"under the torques tau0=0, tau1=0, tau2=1e\+09|: q\d=nan at t=0.001)"),
])
def test_plant_divergence_is_an_error_not_nan(fmu_dir, torque, pattern):
    """A torque far beyond the actuators drives the plant out of its model's validity, over a
    few steps (the deflection bound names the coordinate and the time) or within one step (the
    integrator fails: named with the interval and the torques): doStep is a Discard with one
    error line, and the outputs keep the last state, finite."""
    f = LoggedFmu(fmu_dir / "SpaceRobotPlant.fmu")
    try:
        f.initialize()
        f.set(["tau2"], [torque])
        with pytest.raises(FMICallException) as info:
            for k in range(500):
                f.slave.doStep(k * H, H)
        assert info.value.status == DISCARD
        errors = f.errors()
        assert re.search(pattern, errors[0]) and "\n" not in errors[0], errors
        assert np.all(np.isfinite(f.get()))
    finally:
        f.free()


# ---------------------------------------------------------------- invalid parameters
# docs/robustness.md, "Invalid parameters per FMU", row by row: (the parameters the row names, a
# trailing * expanding over the FMU's parameters; values at the boundary and beyond; the message
# the FMU gives for each). `invalid_cases` expands them against the model descriptions and adds
# the "Every FMU" row: every Real parameter of every FMU NaN and +-inf.
_PLANT_ROWS = [
    ("l0 l1 l2 m0 J0 rho1 rho2 EI1 EI2 k_chi", (0.0, -1.0), "{p}={v!r}: must be > 0"),
    ("hub_mass* hub_inertia* zeta_*", (-0.1, -1.0), "{p}={v!r}: must be >= 0"),
]
INVALID_ROWS = {
    "SpaceRobotPlant": _PLANT_ROWS + [
        ("substep_fraction", (0.0, -0.5, 1.5), "{p}={v!r}: must be in (0, 1]"),
        ("deflection_limit", (0.0, -1.0), "{p}={v!r}: must be > 0"),
    ],
    "DeadZoneActuator": [
        ("b_l1 b_l2", (0.0, 0.5), "{p}={v!r}: must be < 0 (left width, Eq. 21)"),
        ("b_r1 b_r2", (0.0, -1.0), "{p}={v!r}: must be > 0 (right width, Eq. 21)"),
        ("m_l* m_r*", (0.0, -2.0), "{p}={v!r}: must be > 0 (slope, Eq. 21)"),
        ("arrangement", (2, -1), "{p}={v!r}: must be 0 (slow_command) or 1 (joint_command)"),
    ],
    "SlowController": [
        ("c1 c2 eta2 beta1 beta2 lambda1 lambda2 nominal_mass_factor nominal_inertia_factor fuzzy_width", (0.0, -1.0),
         "{p}={v!r}: must be finite and > 0"),
        ("n_rules", (0, -3), "{p}={v!r}: must be an integer >= 1 (Table 1: 5)"),
    ],
    "FastController": [
        ("Q", (-1.0,), "Q: must be positive semi-definite (min eigenvalue {v:g})"),
        ("R", (0.0, -1.0), "R: must be positive definite (min eigenvalue {v:g})"),
        ("design", (5, -1), "{p}={v!r}: must be 0 (continuous) or 1 (discrete)"),
        ("sample_period", (0.0, -1e-3), "{p}={v!r}: must be finite and > 0"),
        ("reschedule_interval", (-1.0,), "{p}={v!r}: must be finite and >= 0"),
    ],
    "Reference": [
        ("profile", (7, -1), "{p}={v!r}: must be 0 (constant) or 1 (quintic)"),
        ("duration", (0.0, -2.0), "{p}={v!r}: must be finite and > 0"),
    ],
}
CARRIES_THE_PLANT = ("SlowController", "FastController")     # "the plant parameters it carries as the plant does"


def _expand(names, parameters):
    out = []
    for token in names.split():
        matched = [p for p in parameters if p.startswith(token[:-1])] if token.endswith("*") else \
            [token] if token in parameters else []
        out += matched
    return out


def invalid_cases(fmu_dir):
    """[(FMU, parameter, value, message)] of every row above and of the non-finite row."""
    from fmpy import read_model_description
    cases = []
    for model in ALL_FMUS:
        variables = read_model_description(str(fmu_dir / f"{model}.fmu")).modelVariables
        parameters = [v.name for v in variables if v.causality == "parameter"]
        for names, values, message in INVALID_ROWS[model]:
            expanded = _expand(names, parameters)
            assert len(expanded) >= len(names.split()), (model, names, "a parameter of the row is not in the FMU")
            cases += [(model, p, v, message.format(p=p, v=v)) for p in expanded for v in values]
        if model in CARRIES_THE_PLANT:
            for names, values, message in _PLANT_ROWS:
                cases += [(model, p, values[-1], message.format(p=p, v=values[-1])) for p in _expand(names, parameters)]
        real = [v.name for v in variables if v.causality == "parameter" and v.type == "Real"]
        for k, p in enumerate(real):
            for v in (math.nan, (math.inf, -math.inf)[k % 2]):
                cases.append((model, p, v, f"{p}={v!r}: must be finite"))
    return cases


def _output_start_values(fmu_dir, model, param, value):
    """What the outputs are after a refused initialization: the plant's states at their start
    parameters (`q0_start` ... `dchi_start`: the model description's start, or the value set),
    NaN for its energy and angular momentum; every other FMU's outputs 0.0."""
    from fmpy import read_model_description
    variables = read_model_description(str(fmu_dir / f"{model}.fmu")).modelVariables
    start = {v.name: float(v.start) for v in variables if v.causality == "parameter" and v.start is not None
             and v.type == "Real"}
    if param in start:
        start[param] = float(value)
    outputs = [v.name for v in variables if v.causality == "output"]
    if model != "SpaceRobotPlant":
        return [0.0] * len(outputs)
    return [math.nan if n in ("energy", "angular_momentum") else start[f"{n}_start"] for n in outputs]


_CHILD = textwrap.dedent(r"""
    import gc, json, math, shutil, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from orchestrator.fmu import Fmu
    fmu_dir, mode, cases = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
    def live(model):
        gc.collect()
        return sum(1 for o in gc.get_objects() if type(o).__name__ == model and hasattr(o, "log_queue"))
    def call(f, *args):
        try:
            f(*args)
            return 0
        except FMICallException as exc:
            return exc.status
    out, unzipped, descriptions, counted_models = [], {}, {}, set()
    for model, param, value in cases:
        path = f"{fmu_dir}/{model}.fmu"
        if model not in unzipped:          # once per FMU (instances may share an unzipped FMU)
            unzipped[model], descriptions[model] = extract(path), read_model_description(path)
        md, unzip = descriptions[model], unzipped[model]
        f = Fmu(path, model, md=md, unzip=unzip).instantiate()     # the one FMU driver
        s = f.slave
        del f.messages[:]
        f.enter_initialization(0.0)
        r = {}
        if mode == "parameter":
            f.set_parameters({param: value})
            outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
            r["initial_unknowns"] = s.getReal(outputs)     # a host may ask, with the bad parameter set
            r["exit"] = call(s.exitInitializationMode)
            r["outputs"] = s.getReal(outputs)
            r["step"] = call(s.doStep, 0.0, 1e-3)
            r["terminate"] = call(s.terminate)
        elif mode == "bug":         # a bug (ZeroDivisionError) in an input's setter: fmi2Fatal, harmless
            s.exitInitializationMode()
            obj = next(o for o in gc.get_objects() if type(o).__name__ == model and hasattr(o, "log_queue"))
            def bug(*args):
                raise ZeroDivisionError("injected bug")
            obj._set_input = bug
            del obj
            first_input = [v.valueReference for v in md.modelVariables if v.causality == "input"][:1]
            r["set_bug"] = call(s.setReal, first_input, [1.0])
            r["terminate_after_fatal"] = call(s.terminate)
        else:                       # an exception inside an FMI call: fmi2Fatal, must stay harmless
            s.exitInitializationMode()
            state = s.deSerializeFMUstate(b"not a pickled FMU state")
            r["set_state"] = call(s.setFMUstate, state)
            r["terminate_after_fatal"] = call(s.terminate)
        counted = mode != "parameter" or model not in counted_models    # (gc: 70 % of the time)
        counted_models.add(model)
        r["alive_before_free"] = live(model) if counted else 1
        s.freeInstance()
        r["alive_after_free"] = live(model) if counted else 0
        r["errors"] = [m for st, m in f.messages if st >= 3]
        out.append(r)
    for folder in unzipped.values():
        shutil.rmtree(folder, ignore_errors=True)
    print(json.dumps(out))
    print(json.dumps({model: live(model) for model in unzipped}))    # every instance freed, none left
""")


def _run_child(fmu_dir, mode, cases):
    res = subprocess.run([sys.executable, "-c", _CHILD, str(fmu_dir), mode, json.dumps(cases)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, f"host crashed (rc {res.returncode}):\n{res.stderr[-3000:]}"
    results, left = (json.loads(line) for line in res.stdout.strip().splitlines()[-2:])
    assert set(left.values()) == {0}, f"slave objects left after every fmi2FreeInstance: {left}"
    return results


def test_invalid_parameters_are_refused_naming_the_parameter(fmu_dir):
    """Every invalid parameter of docs/robustness.md's tables (`invalid_cases`: each row's
    parameters at the boundary and beyond, every Real parameter NaN and +-inf), all in one host
    process: fmi2ExitInitializationMode logs one error line, `<FMU>: initialization rejected:
    <the row's message>`, and returns OK (pythonfmu could only say Fatal, which libcosim cannot
    survive: see docs/robustness.md); the outputs are their start values (`_output_start_values`);
    the doStep returns Discard repeating the reason; terminate and free work; no slave object
    leaks (counted after the first instance of each FMU, and after all)."""
    cases = invalid_cases(fmu_dir)
    results = _run_child(fmu_dir, "parameter", [list(c[:3]) for c in cases])
    wrong = []
    for (model, param, value, text), r in zip(cases, results):
        refusal = [m for m in r["errors"] if "initialization rejected" in m]
        problems = [
            r["exit"] == 0 and r["step"] == DISCARD and r["terminate"] == 0 or "statuses",
            refusal[:1] == [f"{model}: initialization rejected: {text}"] or "refusal",
            all("\n" not in m for m in r["errors"]) or "one line",
            f"{model}: doStep refused (initialization rejected: {text})" in r["errors"] or "doStep",
            np.array_equal(r["outputs"], _output_start_values(fmu_dir, model, param, value), equal_nan=True)
            or "outputs",
            (r["alive_before_free"], r["alive_after_free"]) == (1, 0) or "leak",
        ]
        if any(p is not True for p in problems):
            wrong.append((model, param, value, [p for p in problems if p is not True], r))
    assert not wrong, f"{len(wrong)} of {len(cases)} cases: {wrong[:3]}"
    assert len(cases) > 250


def test_the_tables_examples_and_parameters_are_all_tried(fmu_dir):
    """docs/robustness.md's "Invalid parameters per FMU" table, read as written: every parameter
    a row names in backticks (wildcards too) is among `invalid_cases`' parameters of that FMU,
    and every message the row quotes is one of their messages (or part of one)."""
    text = (REPO / "docs" / "robustness.md").read_text()
    table = text.split("## Invalid parameters per FMU", 1)[1].split("\n## ", 1)[0]
    rows = [line.split("|")[1:-1] for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    rows = [r for r in rows if r[0].strip() != "FMU"]
    assert sorted(r[0].strip() for r in rows) == sorted(ALL_FMUS)
    cases = invalid_cases(fmu_dir)
    for model, refused, examples in ((r[0].strip(), r[1], r[2]) for r in rows):
        tried = {p for m, p, _, _ in cases if m == model}
        messages = [t for m, _, _, t in cases if m == model]
        for token in " ".join(re.findall(r"`([^`]*)`", refused)).split():
            if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*\*?", token):
                continue                      # not a name (a value such as 0 or 1)
            assert (token.endswith("*") and any(p.startswith(token[:-1]) for p in tried)) or token in tried, \
                (model, token)
        for example in re.findall(r"`([^`]*)`", examples):
            assert any(example in m for m in messages), (model, example)


def test_a_python_exception_in_an_fmi_call_is_harmless(fmu_dir):
    """The one remaining way to get fmi2Fatal from our FMUs is host misuse, e.g. setting an FMU
    state from bytes that are not one: fmi2SetFMUstate returns Fatal with the reason logged,
    and neither fmi2Terminate (outside the FMI rules after Fatal, but hosts do it: fmpy's
    simulate_fmu in its finally, libcosim on destruction) nor fmi2FreeInstance crashes, three
    times over in one process (pythonfmu 0.7 released its references twice: the second Fatal
    in a process crashed it before fmus/base.py compensated), and nothing leaks."""
    cases = [[n, None, None] for n in ("SpaceRobotPlant", "FastController", "SpaceRobotPlant")]
    for r in _run_child(fmu_dir, "badstate", cases):
        assert r["set_state"] == FATAL and r["terminate_after_fatal"] == 0, r
        assert any("not a serialized FMU state" in m for m in r["errors"]), r
        assert r["alive_before_free"] == 1 and r["alive_after_free"] == 0, r


def _slave_object(model, instance):
    """The Python slave object behind instance `instance` of `model` (pythonfmu runs it in this
    interpreter), to inject a bug into that one instance."""
    import gc
    gc.collect()                    # instances freed earlier, not yet collected
    found = [o for o in gc.get_objects() if type(o).__name__ == model and hasattr(o, "log_queue")
             and getattr(o, "instance_name", None) == instance]
    assert len(found) == 1, found
    return found[0]


def _injected_bug(*args):
    raise ZeroDivisionError("injected bug")


@pytest.mark.parametrize("name", ALL_FMUS)
def test_a_bug_in_do_step_is_a_discard_with_the_traceback(fmu_dir, name):
    """An unexpected Python error inside fmi2DoStep (a ZeroDivisionError injected into this one
    instance's step): that doStep returns fmi2Discard, the log holds the traceback (ending in
    the error, through the injected function) and one line naming the error and the time;
    every later doStep is a Discard naming that first reason; fmi2Terminate returns OK."""
    f = LoggedFmu(fmu_dir / f"{name}.fmu", name="buggy")
    try:
        f.initialize()
        if f.inputs:
            f.set(f.inputs, valid_inputs(name))
        f.slave.doStep(0.0, H)
        _slave_object(name, "buggy")._step = _injected_bug
        logged = len(f.messages)
        with pytest.raises(FMICallException) as info:
            f.slave.doStep(H, H)
        assert info.value.status == DISCARD
        errors = [m for s, m in f.messages[logged:] if s >= 3]
        assert len(errors) == 2, errors
        trace, line = errors
        assert trace.startswith("Traceback (most recent call last):") and "in _injected_bug" in trace, trace
        assert trace.rstrip().endswith("ZeroDivisionError: injected bug"), trace
        assert line == "buggy: ZeroDivisionError: injected bug at t=0.001", line
        logged = len(f.messages)
        with pytest.raises(FMICallException) as info:
            f.slave.doStep(2 * H, H)
        assert info.value.status == DISCARD
        assert [m for s, m in f.messages[logged:] if s >= 3] == \
            ["buggy: doStep after an earlier failure (ZeroDivisionError: injected bug at t=0.001)"]
        f.slave.terminate()
    finally:
        f.free()


@pytest.mark.parametrize("name", ["SlowController", "FastController", "DeadZoneActuator"])
def test_a_bug_while_computing_outputs_is_an_error_and_the_next_step_a_discard(fmu_dir, name):
    """The same bug in a direct-feedthrough output's computation (on fmi2GetReal): not fmi2Fatal
    but an error log naming it and the time; the read returns the last outputs; the next doStep
    is a Discard naming it."""
    f = LoggedFmu(fmu_dir / f"{name}.fmu", name="buggy")
    try:
        f.initialize()
        f.set(f.inputs, valid_inputs(name))
        good = f.get()
        _slave_object(name, "buggy")._compute_outputs = _injected_bug
        f.set(f.inputs, np.array(valid_inputs(name)) * 1.5)
        assert np.array_equal(f.get(), good)
        reason = "computing outputs at t=0.0: ZeroDivisionError: injected bug"
        assert f.errors() == [f"buggy: {reason}"], f.errors()
        with pytest.raises(FMICallException) as info:
            f.slave.doStep(0.0, H)
        assert info.value.status == DISCARD
        assert f.errors()[-1] == f"buggy: doStep after an earlier failure ({reason})", f.errors()
    finally:
        f.free()


def test_a_bug_in_a_setter_is_a_harmless_fatal(fmu_dir):
    """Elsewhere (here fmi2SetReal of one input, its setter given the injected bug) the error
    becomes fmi2Fatal, memory-safe: fmi2Terminate and fmi2FreeInstance after it work, nothing
    leaks, in one child process for every FMU with inputs."""
    for r in _run_child(fmu_dir, "bug", [[n, None, None] for n in WITH_INPUTS]):
        assert r["set_bug"] == FATAL and r["terminate_after_fatal"] == 0, r
        assert r["alive_before_free"] == 1 and r["alive_after_free"] == 0, r


# ---------------------------------------------------------------- the master and the CLI
def _one_line(exc):
    text = str(exc)
    assert "\n" not in text, text
    return text


@pytest.mark.parametrize("override,culprit", [
    ("plant.l1=-1", "plant: initialization failed: .*l1=-1.0: must be > 0"),
    ("actuator.b_r2=0", "actuator: initialization failed: .*b_r2=0.0: must be > 0"),
    ("fast_controller.R=0", "fast_controller: initialization failed: .*R: must be positive definite"),
    ("slow_controller.n_rules=0", "slow_controller: initialization failed: .*n_rules=0"),
])
def test_master_reports_invalid_parameter_in_one_line(ssp_dir, override, culprit):
    """Through the master: it stops at initialization (the FMU's error log), one line."""
    spec = scenarios.load("practical_wAFA", ssp_dir).override([override])
    with pytest.raises(CoSimulationError) as info:
        CoSimulation(spec, 1e-3, 0.002, quiet=True).run()
    assert re.search(culprit, _one_line(info.value)), str(info.value)


def _ssp_with(ssp_dir, tmp_path, edit, name="edited"):
    """A copy of practical_wAFA.ssp whose SystemStructure.ssd went through edit(text)."""
    src = ssp_dir / "practical_wAFA.ssp"
    dst = tmp_path / f"{name}.ssp"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return dst


def test_unknown_variable_in_ssp_connection_is_named(ssp_dir, tmp_path):
    path = _ssp_with(ssp_dir, tmp_path, lambda t: t.replace(
        'startElement="plant" startConnector="q0" endElement="slow_controller" endConnector="q0"',
        'startElement="plant" startConnector="q0" endElement="slow_controller" endConnector="q7"'))
    with pytest.raises(CoSimulationError) as info:
        CoSimulation(read_ssp(path), 1e-3, 0.002, quiet=True).run()
    assert "slow_controller has no variable 'q7'" in _one_line(info.value)


def test_unknown_parameter_in_ssp_binding_is_named(ssp_dir, tmp_path):
    path = _ssp_with(ssp_dir, tmp_path, lambda t: t.replace(
        '<ssv:Parameter name="hub_inertia1">', '<ssv:Parameter name="hub_inertia9">'))
    with pytest.raises(CoSimulationError) as info:
        CoSimulation(read_ssp(path), 1e-3, 0.002, quiet=True).run()
    assert "plant.hub_inertia9: no such variable" in _one_line(info.value)


def test_missing_fmu_in_ssp_is_named(ssp_dir, tmp_path):
    path = _ssp_with(ssp_dir, tmp_path, lambda t: t.replace("resources/Reference.fmu", "resources/Nowhere.fmu"))
    with pytest.raises(ValueError, match="component reference: resources/Nowhere.fmu is not in"):
        read_ssp(path)


def test_causality_mismatch_is_named(fmu_dir):
    """Output to output, and input as the start of a connection."""
    a, p = fmu_dir / "DeadZoneActuator.fmu", fmu_dir / "SpaceRobotPlant.fmu"
    for conn, text in [(Connection("p", "q0", "a", "tau0"), "a.tau0 is output, the end must be input"),
                       (Connection("a", "tau_c0", "p", "tau0"), "a.tau_c0 is input, the start must be output")]:
        spec = SystemSpec("bad", {"a": a, "p": p}, [conn])
        with pytest.raises(CoSimulationError) as info:
            CoSimulation(spec, 1e-3, 0.002, quiet=True).run()
        assert text in _one_line(info.value)


def test_input_connected_twice_is_named(fmu_dir):
    a, p = fmu_dir / "DeadZoneActuator.fmu", fmu_dir / "SpaceRobotPlant.fmu"
    spec = SystemSpec("bad", {"a": a, "p": p}, [Connection("a", "tau0", "p", "tau0"), Connection("a", "tau1", "p", "tau0")])
    with pytest.raises(CoSimulationError) as info:
        CoSimulation(spec, 1e-3, 0.002, quiet=True).run()
    assert "input p.tau0 is connected twice" in _one_line(info.value)


def test_recording_a_non_output_is_named(ssp_dir):
    spec = scenarios.load("practical_wAFA", ssp_dir)
    with pytest.raises(CoSimulationError) as info:
        CoSimulation(spec, 1e-3, 0.002, record=["plant.tau0"], quiet=True).run()
    assert "cannot record plant.tau0: not an output of the system" in _one_line(info.value)


def test_parameter_binding_to_a_non_parameter_is_named(fmu_dir):
    spec = SystemSpec("bad", {"p": fmu_dir / "SpaceRobotPlant.fmu"}, [], {"p": {"q0": 1.0}})
    with pytest.raises(CoSimulationError) as info:
        CoSimulation(spec, 1e-3, 0.002, quiet=True).run()
    assert "parameter p.q0: causality is output, not parameter" in _one_line(info.value)


def test_master_refusals_before_the_run_are_one_line(ssp_dir):
    """Bad step/stop time/algorithm/decimation: ValueError (as before) that is also a
    CoSimulationError, so that the CLI reports them in one line."""
    spec = scenarios.load("practical_wAFA", ssp_dir)
    for kwargs, text in [(dict(step=3e-4, stop_time=1e-3), "does not divide"), (dict(step=0.0, stop_time=1.0), "step=0.0"),
                         (dict(step=1e-3, stop_time=1.0, algorithm="newton"), "algorithm='newton'"),
                         (dict(step=1e-3, stop_time=1.0, decimation=0), "decimation=0")]:
        with pytest.raises(ValueError) as info:
            CoSimulation(spec, **kwargs)
        assert isinstance(info.value, CoSimulationError) and text in _one_line(info.value)


def _cli(tmp_path, fmu_dir, ssp_dir, *args):
    build = tmp_path / "build"
    if not build.exists():
        shutil.copytree(fmu_dir, build / "fmus")
        (build / "ssp").mkdir()
        for ssp in ssp_dir.glob("*.ssp"):
            shutil.copy(ssp, build / "ssp")
    cmd = [sys.executable, "-m", "orchestrator.cli", "--build-dir", str(build), "run", *args,
           "--out", str(tmp_path / "out"), "--quiet", "--no-build"]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)


def test_cli_failure_mid_run_is_one_line_with_partial_csv(tmp_path, fmu_dir, ssp_dir):
    """The paper's loop at 1 ms diverges within milliseconds: exit status non-zero, the last
    stderr line is one 'error:' line naming the instance, the time and the coordinate, and the
    CSV and metadata up to the failure are written."""
    res = _cli(tmp_path, fmu_dir, ssp_dir, "paper_wAFA", "--step", "1e-3", "--stop-time", "0.05")
    assert res.returncode == 1, res.stderr
    last = res.stderr.strip().splitlines()[-1]
    assert re.match(r"error: plant: fmi2DoStep returned Discard at t=\S+: .*(xi\d_\d|chi|q\d)", last), res.stderr
    rows = (tmp_path / "out" / "paper_wAFA.csv").read_text().splitlines()
    assert rows[0].startswith("time,") and 1 < len(rows) - 1 < 51
    meta = json.loads((tmp_path / "out" / "paper_wAFA.json").read_text())
    assert meta["error"] and "fmi2DoStep returned Discard" in meta["error"]


@pytest.mark.parametrize("args,text", [
    (["practical_wAFA", "--stop-time", "0.01", "--set", "plant.l1=-1"], "error: plant: initialization failed: .*l1=-1.0"),
    (["practical_wAFA", "--step", "3e-4", "--stop-time", "0.001"], "error: step 0.0003 does not divide"),
    (["practical_wAFA", "--stop-time", "0.01", "--set", "plant.nosuch=1"], "error: override 'plant.nosuch=1': plant has no parameter 'nosuch'"),
])
def test_cli_refusals_are_one_line_and_do_not_crash(tmp_path, fmu_dir, ssp_dir, args, text):
    """rc 1 (not a signal: the bad-parameter case segfaulted at exit before the fix)."""
    res = _cli(tmp_path, fmu_dir, ssp_dir, *args)
    assert res.returncode == 1, (res.returncode, res.stderr)
    last = res.stderr.strip().splitlines()[-1]
    assert re.match(text, last), res.stderr
    assert "Traceback" not in res.stderr
