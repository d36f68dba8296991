"""Saved states that are hostile or wrong, the FMI 2.0 call sequence, the ctypes boundary
(issue 16, items 1 and 6; issue 23, item 4).

- A serialized state is a fixed binary layout (fmus/fmu_state.py), never pickle: a crafted
  pickle runs nothing. A state that does not fit the instance (a field of the wrong length,
  missing, None, of another dtype, not finite; another model; truncated or garbage bytes;
  parameters that build no model) is refused by fmi2SetFMUstate with an error naming the field,
  and the instance is unchanged: its next steps equal, bitwise, those of a twin that never saw
  the state. pythonfmu 0.7 can only return fmi2Fatal from fmi2SetFMUstate (docs/robustness.md),
  so the refusal is Fatal; the host keeps working.
- Calls FMI 2.0 forbids in the instance's phase are refused naming the variable and the phase.

The cases that end in fmi2Fatal run in one child process under PYTHONMALLOC=debug and
MALLOC_CHECK_=3 (Python's and glibc's heap checks: a write past an array or a double free
aborts the child), which must exit 0 after stepping every instance on.
"""
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tests.fmu_runner import FmuDriver

REPO = Path(__file__).resolve().parent.parent
DISCARD, FATAL = 2, 4

_CHILD = textwrap.dedent(r"""
import json, os, pickle, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
from fmpy.fmi1 import FMICallException
from fmus import fmu_state
from fmus.fmu_state import FmuState
from tests.fmu_runner import FmuDriver

fmu_dir, scratch = sys.argv[2], sys.argv[3]
H = 1e-3
INPUTS = {
    "SpaceRobotPlant": lambda k: [3.0 * np.sin(20 * k * H), -1.0, 0.5],
    "SlowController": lambda k: [0.1 * np.sin(k * H), 0.2, -0.3, 0.5, -0.2, 0.1, 0.0, 0.785, -0.785, 0, 0, 0],
    "FastController": lambda k: [0.0, 0.785, -0.785] + [0.01 * np.sin(k * H)] * 5 + [0.1] * 8 + [10.0, 5.0, -5.0],
}


def status(f, *args):
    try:
        f(*args)
        return 0
    except FMICallException as exc:
        return exc.status


def open_pair(model):
    a, b = (FmuDriver(f"{fmu_dir}/{model}.fmu", name) for name in ("victim", "twin"))
    return a, b


def step_pair(a, b, model, k):
    # one step of both with the same inputs: True if their outputs are bitwise equal after it
    for f in (a, b):
        f.set(f.inputs, INPUTS[model](k))
    sa, sb = status(a.slave.doStep, k * H, H), status(b.slave.doStep, k * H, H)
    return sa == sb == 0 and bool(np.array_equal(a.get(), b.get()))


class Evil:
    # unpickling calls eval: creates a file and returns a dict (the payload the issue ran)
    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return eval, (f"open({self.path!r}, 'w').close() or {{'time': 0.0}}",)


def variant(state, change):
    fields = {k: (np.array(v) if isinstance(v, np.ndarray) else v) for k, v in state.fields.items()}
    digest = change(fields)            # a new digest, or None (or the popped value): the state's
    digest = digest if isinstance(digest, bytes) else state.digest
    return fmu_state.encode(FmuState(state.model_identifier, digest, fields))


def setitem(name, value):
    return lambda f: f.__setitem__(name, value(f[name]) if callable(value) else value)


results = {"states": [], "round_trip": {}, "sequence": []}
other = FmuDriver(f"{fmu_dir}/FastController.fmu", "other")
other.initialize()
other_state = other.slave.getFMUstate()
other_blob = other.slave.serializeFMUstate(other_state)
marker = os.path.join(scratch, "pickle_ran")

for model, field in [("SpaceRobotPlant", "y"), ("SlowController", "x"), ("FastController", "_gain_K")]:
    a, b = open_pair(model)
    a.initialize()
    b.initialize()
    k = 0
    for k in range(5):
        step_pair(a, b, model, k)
    good = a.slave.serializeFMUstate(a.slave.getFMUstate())
    st = fmu_state.decode(good)

    def nonfinite(v):
        v = np.array(v)
        v.ravel()[1] = np.nan
        return v

    cases = {
        "wrong length": variant(st, setitem(field, lambda v: v.ravel()[:-1].copy())),
        "missing": variant(st, lambda f: f.pop(field)),
        "None": variant(st, setitem(field, None)),
        "wrong dtype": variant(st, setitem(field, lambda v: v.astype(np.int64))),
        "non-finite": variant(st, setitem(field, nonfinite)),
    }
    if model == "SpaceRobotPlant":
        cases.update({
            "pickle payload": pickle.dumps(Evil(marker), protocol=2),
            "truncated": good[:len(good) // 2],
            "garbage": bytes(range(256)) * 3,
            "another model's bytes": other_blob,
            "another model's state": other_state,      # in memory: fmi2GetFMUstate of another FMU
            "another interface": variant(st, lambda f: b"\x00" * 32),
            "a time of the wrong type": variant(st, setitem("time", "0.005")),
            "invalid parameter": variant(st, setitem("l1", -1.0)),
            "unknown phase": variant(st, setitem("phase", "running")),
        })
    for case, blob in cases.items():
        before = len(a.messages)
        if isinstance(blob, bytes):
            r_des = 0
            try:
                state = a.slave.deSerializeFMUstate(blob)
            except FMICallException as exc:
                r_des, state = exc.status, None
        else:
            r_des, state = 0, blob
        r_set = status(a.slave.setFMUstate, state) if state is not None else None
        if state is not None and state is not other_state:
            a.slave.freeFMUstate(state)
        k += 1
        same = step_pair(a, b, model, k)
        results["states"].append({"model": model, "case": case, "deserialize": r_des, "set": r_set,
                                  "errors": [m for s, m in a.messages[before:] if s >= 3],
                                  "unchanged": same, "pickle_ran": os.path.exists(marker)})
    # the process survives further steps, and a valid round trip is still bitwise
    same = all(step_pair(a, b, model, j) for j in range(k + 1, k + 21))
    k += 21
    blob = a.slave.serializeFMUstate(a.slave.getFMUstate())
    first = []
    for j in range(k, k + 10):
        step_pair(a, b, model, j)
        first.append(a.get().tolist())
    restored = a.slave.deSerializeFMUstate(blob)
    r_set = status(a.slave.setFMUstate, restored)
    a.slave.freeFMUstate(restored)
    again = []
    for j in range(k, k + 10):
        a.set(a.inputs, INPUTS[model](j))
        a.slave.doStep(j * H, H)
        again.append(a.get().tolist())
    results["round_trip"][model] = {"twins_equal_after": same, "set": r_set, "bitwise": first == again,
                                    "moved": first[0] != first[-1]}
    a.free()
    b.free()
other.slave.freeFMUstate(other_state)
other.free()

# ---- the FMI 2.0 call sequence
seq = results["sequence"]
def record(what, r, f, before):
    seq.append({"call": what, "status": r, "errors": [m for s, m in f.messages[before:] if s >= 3]})

for model, switch, integer in [("SpaceRobotPlant", "compiled_kernels", None),
                               ("SlowController", "use_approximator", "n_rules")]:
    a, b = open_pair(model)
    s = a.slave
    n = len(a.messages)
    record(f"{model} doStep in instantiated", status(s.doStep, 0.0, H), a, n)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    n = len(a.messages)
    record(f"{model} doStep in initialization mode", status(s.doStep, 0.0, H), a, n)
    s.exitInitializationMode()
    b.initialize()
    first = a.outputs[0]
    tries = [("setReal c1" if model == "SlowController" else "setReal l1", lambda: s.setReal(
                 [a.vr["c1" if model == "SlowController" else "l1"]], [1.5 if model == "SlowController" else 1.7])),
             (f"setBoolean {switch}", lambda: s.setBoolean([a.vr[switch]], [False])),
             (f"setReal output {first}", lambda: s.setReal([a.vr[first]], [1.0])),
             ("enterInitializationMode again", lambda: s.enterInitializationMode()),
             ("setupExperiment again", lambda: s.setupExperiment(startTime=1.0))]
    if integer:
        tries.append((f"setInteger {integer}", lambda: s.setInteger([a.vr[integer]], [3])))
    for what, call in tries:
        n = len(a.messages)
        record(f"{model} {what} in step mode", status(call), a, n)
    same = all(step_pair(a, b, model, k) for k in range(10))
    seq.append({"call": f"{model} steps equal a twin's after the refusals", "value": same})
    if model == "SpaceRobotPlant":      # all or nothing: the input before the refused parameter is not set
        tau0 = s.getReal([a.vr["tau0"]])[0]
        n = len(a.messages)
        record(f"{model} setReal tau0 and l1 in step mode", status(s.setReal, [a.vr["tau0"], a.vr["l1"]], [99.0, 1.7]),
               a, n)
        seq.append({"call": f"{model} tau0 kept", "value": s.getReal([a.vr["tau0"]])[0] == tau0 != 99.0})
    # read after the steps: a read before the first step latches the SlowController's state
    # from the inputs of that moment (by design), which the twin would not share
    name = "c1" if model == "SlowController" else "l1"
    seq.append({"call": f"{model} {name} after the refusals", "value": s.getReal([a.vr[name]])[0]})
    s.terminate()
    n = len(a.messages)
    record(f"{model} doStep in terminated", status(s.doStep, 10 * H, H), a, n)
    n = len(a.messages)
    record(f"{model} setReal input in terminated", status(s.setReal, [a.vr[a.inputs[0]]], [1.0]), a, n)
    seq.append({"call": f"{model} getReal in terminated", "value": bool(np.isfinite(a.get()).all())})
    a.slave.freeInstance()
    b.free()
print(json.dumps(results))
""")


@pytest.fixture(scope="module")
def child(fmu_dir, tmp_path_factory):
    """The child's results (one process, heap checks on); it must exit 0."""
    scratch = tmp_path_factory.mktemp("state_safety")
    env = dict(os.environ, PYTHONMALLOC="debug", MALLOC_CHECK_="3")
    res = subprocess.run([sys.executable, "-c", _CHILD, str(REPO), str(fmu_dir), str(scratch)],
                         capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, f"host crashed (rc {res.returncode}):\n{res.stderr[-3000:]}"
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["scratch"] = scratch
    return out


def _case(child, model, case):
    found = [r for r in child["states"] if r["model"] == model and r["case"] == case]
    assert len(found) == 1, (model, case)
    return found[0]


def test_a_crafted_pickle_runs_nothing(child):
    r = _case(child, "SpaceRobotPlant", "pickle payload")
    assert not r["pickle_ran"] and not (child["scratch"] / "pickle_ran").exists(), r
    assert r["deserialize"] == 0 and r["set"] == FATAL, r
    assert any("not a serialized FMU state" in m for m in r["errors"]), r
    assert r["unchanged"], r


# (model, case, text the error names)
REFUSED = [(m, "wrong length", f"field {f}: shape") for m, f in
           [("SpaceRobotPlant", "y"), ("SlowController", "x"), ("FastController", "_gain_K")]]
REFUSED += [(m, "missing", f"field {f}: missing") for m, f in
            [("SpaceRobotPlant", "y"), ("SlowController", "x"), ("FastController", "_gain_K")]]
REFUSED += [(m, "None", f"field {f}: none, expected a float64 array") for m, f in
            [("SpaceRobotPlant", "y"), ("SlowController", "x"), ("FastController", "_gain_K")]]
REFUSED += [(m, "wrong dtype", f"field {f}: int64 array, expected float64") for m, f in
            [("SpaceRobotPlant", "y"), ("SlowController", "x"), ("FastController", "_gain_K")]]
REFUSED += [(m, "non-finite", f"field {f}: entry 1 = nan, must be finite") for m, f in
            [("SpaceRobotPlant", "y"), ("SlowController", "x"), ("FastController", "_gain_K")]]
REFUSED += [
    ("SpaceRobotPlant", "truncated", "truncated: "),
    ("SpaceRobotPlant", "garbage", "not a serialized FMU state"),
    ("SpaceRobotPlant", "another model's bytes", "a state of 'FastController', not of 'SpaceRobotPlant'"),
    ("SpaceRobotPlant", "another model's state", "a state of 'FastController', not of 'SpaceRobotPlant'"),
    ("SpaceRobotPlant", "another interface", "with another interface"),
    ("SpaceRobotPlant", "a time of the wrong type", "field time: str '0.005', expected float64"),
    ("SpaceRobotPlant", "invalid parameter", "the state's parameters are invalid: l1=-1.0: must be > 0"),
    ("SpaceRobotPlant", "unknown phase", "field phase: 'running', not one of"),
]


@pytest.mark.parametrize("model,case,text", REFUSED, ids=[f"{m}-{c}" for m, c, _ in REFUSED])
def test_a_state_that_does_not_fit_is_refused_and_changes_nothing(child, model, case, text):
    """fmi2DeSerializeFMUstate accepts any bytes (pythonfmu calls it on the class, where an
    exception could not be made memory-safe); fmi2SetFMUstate refuses the state with one error
    line naming the field, and the victim's next step equals its twin's bitwise."""
    r = _case(child, model, case)
    assert r["deserialize"] == 0 and r["set"] == FATAL, r
    refusal = [m for m in r["errors"] if "fmi2SetFMUstate refused, the instance is unchanged" in m]
    assert refusal and text in refusal[0] and "\n" not in refusal[0], r
    assert r["unchanged"], r


@pytest.mark.parametrize("model", ["SpaceRobotPlant", "SlowController", "FastController"])
def test_after_the_refusals_the_host_runs_on_and_a_valid_round_trip_is_bitwise(child, model):
    r = child["round_trip"][model]
    assert r["twins_equal_after"] and r["set"] == 0 and r["bitwise"] and r["moved"], r


def _call(child, call):
    found = [r for r in child["sequence"] if r["call"] == call]
    assert len(found) == 1, call
    return found[0]


SEQUENCE = [
    ("SpaceRobotPlant doStep in instantiated", DISCARD, "doStep refused in instantiated"),
    ("SpaceRobotPlant doStep in initialization mode", DISCARD, "doStep refused in initialization mode"),
    ("SpaceRobotPlant setReal l1 in step mode", FATAL, "l1 not set to 1.7 in step mode: l1 is a fixed parameter"),
    ("SpaceRobotPlant setBoolean compiled_kernels in step mode", FATAL,
     "compiled_kernels not set to False in step mode: compiled_kernels is a fixed parameter"),
    ("SpaceRobotPlant setReal output q0 in step mode", FATAL, "q0 not set to 1.0: it is output"),
    ("SpaceRobotPlant enterInitializationMode again in step mode", FATAL,
     "fmi2EnterInitializationMode refused in step mode"),
    ("SpaceRobotPlant setupExperiment again in step mode", FATAL, "fmi2SetupExperiment refused in step mode"),
    ("SpaceRobotPlant setReal tau0 and l1 in step mode", FATAL, "l1 not set to 1.7 in step mode"),
    ("SpaceRobotPlant doStep in terminated", DISCARD, "doStep refused in terminated"),
    ("SpaceRobotPlant setReal input in terminated", FATAL, "fmi2SetReal of tau0 refused in terminated"),
    ("SlowController doStep in instantiated", DISCARD, "doStep refused in instantiated"),
    ("SlowController setReal c1 in step mode", FATAL, "c1 not set to 1.5 in step mode: c1 is a fixed parameter"),
    ("SlowController setInteger n_rules in step mode", FATAL, "n_rules not set to 3 in step mode"),
    ("SlowController setBoolean use_approximator in step mode", FATAL, "use_approximator not set to False"),
    ("SlowController doStep in terminated", DISCARD, "doStep refused in terminated"),
    ("SlowController setReal input in terminated", FATAL, "fmi2SetReal of q0 refused in terminated"),
]


@pytest.mark.parametrize("call,expected,text", SEQUENCE, ids=[c for c, _, _ in SEQUENCE])
def test_calls_fmi2_forbids_in_the_phase_are_refused_naming_it(child, call, expected, text):
    """As the Reference-FMUs: a fixed parameter only before initialization ends, nothing set
    after fmi2Terminate, doStep only in step mode. doStep refuses with fmi2Discard, a setter or
    a lifecycle call with fmi2Fatal (pythonfmu's only refusal there); each with an error naming
    the variable or call and the phase."""
    r = _call(child, call)
    assert r["status"] == expected and any(text in m for m in r["errors"]), r


@pytest.mark.parametrize("model,name", [("SpaceRobotPlant", "l1"), ("SlowController", "c1")])
def test_a_refused_set_leaves_the_value_and_the_dynamics(child, model, name, fmu_dir):
    from fmpy import read_model_description
    default = {v.name: v.start for v in read_model_description(str(fmu_dir / f"{model}.fmu")).modelVariables}[name]
    assert _call(child, f"{model} {name} after the refusals")["value"] == float(default)
    assert _call(child, f"{model} steps equal a twin's after the refusals")["value"] is True
    assert _call(child, f"{model} getReal in terminated")["value"] is True
    if model == "SpaceRobotPlant":
        assert _call(child, f"{model} tau0 kept")["value"] is True     # (a set is all or nothing)


# ---------------------------------------------------------------- the ctypes boundary
def test_kernel_arrays_of_the_wrong_size_dtype_or_layout_are_refused():
    """Every pointer handed to a C kernel is checked first: a KernelArrayError naming the array
    and both sizes, never a read or write past its end."""
    from controllers import compiled as cc
    from controllers.dead_zone import DeadZoneParameters
    from controllers.dsc import SlowController, SlowControllerParameters
    from controllers.lqr import FastController, FastControllerParameters
    from plant import native
    from plant.compiled import CompiledPlant, library
    from plant.model import SpaceRobotModel
    from plant.parameters import PlantParameters

    plant_lib, why = library()
    ctrl_lib, why2 = cc.library()
    if plant_lib is None or ctrl_lib is None:
        pytest.skip(f"no compiled kernels here: {why}; {why2}")
    err = native.KernelArrayError
    kernel = CompiledPlant(SpaceRobotModel(PlantParameters()), plant_lib)
    N = kernel.N
    y, tau = np.zeros(2 * N), np.zeros(3)
    with pytest.raises(err, match=r"kernel array y: 15 elements \(15,\), the kernel writes 16"):
        kernel.bind_step(np.zeros(2 * N - 1), tau, np.ones(2 * N), np.zeros(2 * N))
    with pytest.raises(err, match=r"kernel array tau: 2 elements"):
        kernel.bind_step(y, np.zeros(2), np.ones(2 * N), np.zeros(2 * N))
    with pytest.raises(err, match=r"kernel array bound: dtype int64"):
        kernel.bind_step(y, tau, np.ones(2 * N, dtype=np.int64), np.zeros(2 * N))
    with pytest.raises(err, match=r"kernel array scratch: not C-contiguous"):
        kernel.bind_step(y, tau, np.ones(2 * N), np.zeros(4 * N)[::2])
    with pytest.raises(err, match=r"kernel array out: 15 elements"):
        kernel.rk4(y, tau, 1e-3, 1, np.zeros(2 * N - 1))
    with pytest.raises(err, match=r"kernel array x: 7 elements"):
        kernel.accelerations(np.zeros(N - 1), np.zeros(N), tau)
    slow = cc.CompiledSlowController(SlowController(SlowControllerParameters()), ctrl_lib)
    n = slow.controller.n_state
    with pytest.raises(err, match=rf"kernel array state: {n - 1} elements \({n - 1},\), the kernel writes {n}"):
        slow.bind(np.zeros(n - 1), np.zeros(12), np.zeros(3), np.zeros(n))
    with pytest.raises(err, match=r"kernel array u: 11 elements"):
        slow.output(np.zeros(n), np.zeros(11), np.zeros(3))
    with pytest.raises(err, match=r"kernel array out: 4 elements"):
        slow.update(np.zeros(n), np.zeros(12), 1e-3, np.zeros(4))
    fast = cc.CompiledFastController(FastController(FastControllerParameters()), ctrl_lib)
    with pytest.raises(err, match=r"kernel array u: 18 elements \(18,\), the kernel reads 19"):
        fast.bind(np.zeros(18), np.zeros(3))
    with pytest.raises(err, match=r"kernel array K: shape \(10,\)"):
        fast.set_gain(np.zeros(10))
    dz = cc.CompiledDeadZone(DeadZoneParameters(), ctrl_lib)
    with pytest.raises(err, match=r"kernel array out: dtype float32"):
        dz.output(np.zeros(6), np.zeros(3, dtype=np.float32))
    with pytest.raises(err, match=r"kernel array u: a list"):
        dz.bind([0.0] * 6, np.zeros(3))


# ---------------------------------------------------------------- the FastController's warning
def test_the_too_large_step_warning_fires_once_per_step_size_with_jitter(fmu_dir):
    """A step beyond the fast subsystem's limit is warned about once per instance and step size:
    a step that varies by an ulp or a few (what libcosim and fmpy send, t accumulated in floating
    point) is the same step; a step twice as large is a new one."""
    f = FmuDriver(fmu_dir / "FastController.fmu")
    try:
        f.initialize()
        h, t = 1e-3, 0.0
        for k in range(60):
            step = (k * h + h) - k * h if k % 3 else np.nextafter(h, 1.0)   # jitter of an ulp or so
            f.slave.doStep(t, step)
            t += step
        n_jittered = sum("is beyond" in m for m in f.warnings())
        for _ in range(3):
            f.slave.doStep(t, 2 * h)
            t += 2 * h
        n_total = sum("is beyond" in m for m in f.warnings())
    finally:
        f.free()
    assert n_jittered == 1 and n_total == 2, f.warnings()
