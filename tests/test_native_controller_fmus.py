"""The native SlowController and FastController FMUs (fmus/native/models/slow_controller.c,
fast_controller.c, built by fmus/native_build.py) against the pythonfmu ones
(fmus/slow_controller_fmu.py, fmus/fast_controller_fmu.py with their compiled kernels).

Inputs: the validation kit's closed-loop input history as committed
(tests/data/reference/components/<Model>.csv: the inputs every 10 ms of the recorded loop),
each row held over 10 steps of 1 ms, the same for both FMUs.

Tolerance: both compute tau_c and the state update with the same kernel (controllers/kernel.c's
sr_slow_output and sr_slow_step, the same flags), on the same fuzzy centres and step constants
(bitwise: tests/test_native_controller_setup.py), but the nominal rigid model's fit comes from
the C set-up (rigid_fit.c on plant_setup.c's tensors: ~1.7e-15 relative to numpy's, not
bitwise). Measured over the 500 steps, default and non-default parameters (n_rules 7, another
nominal mass factor and l1, the DSC-woAFA baseline): at most 9.2e-16 of each output's range
(5.0e-14 N m absolute); the tests allow 1e-13 of the range (100x the worst measured, 10^4 inside
the validation kit's 1e-9).

FastController: the same kernel (sr_fast_output) on the C slow-manifold fit (~1.5e-15 of
numpy's), 1/eps etc. (1e-14, from the C stiffness), and the gain from the C Riccati solvers
(riccati.c: Newton / doubling against scipy's Schur method; tests/test_native_riccati.py) on the
C fast subsystem. Measured over the 510 steps: at most 2.2e-13 of each output's range (3.2e-12 N
m) for the paper's continuous design, 4.6e-13 (1.6e-11 N m) for the discrete one, 1.1e-13 with
rescheduling every 20 ms, 3.5e-13 with other weights and plant parameters; the tests allow
FAST_TOLERANCE = 1e-11 of the range (20x the worst measured, 100x inside the validation kit's).
The largest held step and the warning that names it: equal texts (%.3g).

Messages are compared as texts; statuses as the other native FMUs'
(fmi2Discard for a refused initialization's doStep, fmi2Error where pythonfmu says fmi2Fatal).
"""
from __future__ import annotations

import csv
import math
import shutil
import subprocess
import threading

import numpy as np
import pytest

from fmus import native_build
from orchestrator.fmu import Fmu, read_fmu
from plant import native
from tests.test_native_fmus import REPO, _deserialize_status, _serialize, _unzip, assert_same_model_description
from tests.test_native_fmus import c_host  # noqa: F401 (a fixture)

pytestmark = pytest.mark.fmu

MODEL = "SlowController"
FAST = "FastController"
OK, WARNING, DISCARD, ERROR, FATAL = range(5)
H = 1e-3
HOLD = 10                  # steps of H per row of the recorded history (its rows are 10 ms apart)
TOLERANCE = 1e-13          # of each output's range (module docstring)
FAST_TOLERANCE = 1e-11     # (module docstring)
OUTPUTS = ["tau_c0", "tau_c1", "tau_c2"]
PARAMS = {"n_rules": 7, "nominal_mass_factor": 1.2, "l1": 1.3}


@pytest.fixture(scope="module")
def built(native_builds):
    """(the pythonfmu SlowController, the native FMI 2.0 one made from it): the session's build
    (tests/conftest.py `native_builds`)."""
    return native_builds / "fmus" / f"{MODEL}.fmu", native_builds / "fmus" / "native" / f"{MODEL}.fmu"


@pytest.fixture(scope="module")
def fast(built):
    return built[0].with_name(f"{FAST}.fmu"), built[1].with_name(f"{FAST}.fmu")


def history(model=MODEL):
    """(input names, output names, rows of the inputs) of the committed closed-loop history."""
    with open(REPO / "tests" / "data" / "reference" / "components" / f"{model}.csv") as fh:
        rows = list(csv.reader(fh))
    outputs = [n for n in rows[0] if n.startswith("tau_c" if model == MODEL else "tau_f")]
    names = [n for n in rows[0] if n != "time" and n not in outputs]
    data = np.array(rows[1:], float)
    return names, outputs, data[:, [rows[0].index(n) for n in names]]


def steps(f, k0, k1, h=H, model=MODEL, ok=(OK,)):
    names, outputs, rows = history(model)
    out = []
    for k in range(k0, k1):
        f.set(names, list(rows[(k // HOLD) % len(rows)]))
        out.append(list(f.get(outputs)))
        assert f.fmi2DoStep(f.component, k * h, h, 1) in ok, f.messages
    return out


def run(path, params=None, n=None, name="x", model=MODEL, h=H):
    n = len(history(model)[2]) * HOLD if n is None else n
    f = Fmu(path, name).instantiate()
    try:
        f.initialize(params or {})
        return np.array(steps(f, 0, n, h, model, (OK, WARNING))), f.messages
    finally:
        f.free()


def test_fmpy_validate_passes(built, fast):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(built[1])) == [] and validate_fmu(str(fast[1])) == []


def test_model_description_is_the_pythonfmu_ones_field_by_field(built, fast):
    assert_same_model_description(built[0], built[1], MODEL)
    assert_same_model_description(fast[0], fast[1], FAST)


@pytest.mark.parametrize("params", [None, PARAMS, {"use_approximator": False}, {"n_rules": 1}])
def test_outputs_agree_with_the_pythonfmu_controller_on_the_recorded_loop(built, params):
    a, ma = run(built[1], params)
    b, mb = run(built[0], params)
    assert ma == mb == [] and a.shape == b.shape == (510, 3)
    scale = np.ptp(b, axis=0)
    assert np.all(scale > 0)
    worst = np.max(np.abs(a - b) / scale)
    assert worst <= TOLERANCE, worst
    if params is None:                 # really not bitwise (if it were: tighten the docstring)
        assert worst > 0


def test_initialization_mode_outputs_follow_the_inputs_as_pythonfmu(built):
    """Before initialization ends tau_c is that of v2d(0) = v2~(0) of the inputs as they are then
    (a master may iterate set/get there)."""
    names, _, rows = history()

    def preview(path):
        f = Fmu(path, "x").instantiate()
        try:
            f.enter_initialization()
            out = []
            for r in rows[:3]:
                f.set(names, list(r))
                out.append(f.get(OUTPUTS))
            return np.array(out), f.messages
        finally:
            f.free()
    (a, ma), (b, mb) = preview(built[1]), preview(built[0])
    assert ma == mb == []
    assert np.max(np.abs(a - b) / np.max(np.abs(b))) <= TOLERANCE and not np.array_equal(a[0], a[1])


def _statuses(path, script):
    f = Fmu(path, "inst").instantiate()
    try:
        return script(f), list(f.messages)
    finally:
        f.free()


def _init(f, params=None):
    f.enter_initialization()
    f.set_parameters(params or {})
    f.slave.exitInitializationMode()


def _invalid_cases(model):
    from tests.test_robustness import INVALID_ROWS, _PLANT_ROWS, _expand
    from controllers.dsc import slow_table
    from controllers.lqr import fast_table
    from plant import table1
    names = [e.name for e in (slow_table if model == MODEL else fast_table)(table1.MODES)]
    cases = [(p, v, message.format(p=p, v=v)) for rows, values, message in INVALID_ROWS[model]
             for p in _expand(rows, names) for v in values]
    cases += [(p, values[-1], message.format(p=p, v=values[-1])) for rows, values, message in _PLANT_ROWS
              for p in _expand(rows, names)]          # the plant rows it carries (tests/test_robustness.py)
    cases += [("l1", 1e13, None), ("rho2", -math.inf, "rho2=-inf: must be finite")]
    if model == MODEL:
        cases += [("c1", math.nan, "c1=nan: must be finite"), ("fuzzy_width", -math.inf, None)]
    else:
        cases += [("q_design1", math.nan, "q_design1=nan: must be finite"), ("EI1", 1e300, None)]
    return cases


@pytest.mark.parametrize("model", [MODEL, FAST])
def test_invalid_parameters_refused_as_pythonfmu_does(built, fast, model):
    """Every row of these FMUs in tests/test_robustness.py INVALID_ROWS, the plant rows they
    carry, and a few more: the same message, initialization rejected, every doStep Discard."""
    def script(params):
        def go(f):
            _init(f, params)
            return f.fmi2DoStep(f.component, 0.0, H, 1), f.fmi2DoStep(f.component, 0.0, H, 1)
        return go
    cases = _invalid_cases(model)
    assert len(cases) > 20
    paths = built if model == MODEL else fast
    for p, v, reason in cases:
        (sn, mn), (sp, mp) = (_statuses(path, script({p: v})) for path in (paths[1], paths[0]))
        assert sn == sp == (DISCARD, DISCARD), (p, v)
        texts = [t for s, t in mn if s >= ERROR]
        assert texts == [t for s, t in mp if s >= ERROR], (p, v)
        if reason is None:
            assert texts[0].startswith(f"inst: initialization rejected: {p}={v!r}: "), texts[0]
        else:
            assert texts[0] == f"inst: initialization rejected: {reason}"
        assert texts[1].startswith("inst: doStep refused (initialization rejected: ")


@pytest.mark.parametrize("params,inputs,read", [
    ({}, {"dqd0": 1e300}, True),          # tau_c not finite: the wrapper's output failure
    ({}, {"q1": 1e307}, True),
    ({"beta2": 1e308}, {"dq0": 1e300}, False),   # the state update not finite (no output read first)
])
def test_non_finite_results_fail_as_pythonfmu_does(built, params, inputs, read):
    def go(f):
        _init(f, params)
        f.set(list(inputs), list(inputs.values()))
        if read:
            f.get(OUTPUTS)
        return [f.fmi2DoStep(f.component, 0.0, H, 1) for _ in range(2)], list(f.get(OUTPUTS))
    (rn, mn), (rp, mp) = (_statuses(path, go) for path in (built[1], built[0]))
    assert rn == rp and rn[0] == [DISCARD, DISCARD] and mn == mp and len(mn) >= 2, (mn, mp)
    assert "not finite" in mn[0][1] and all(math.isfinite(x) for x in rn[1])
    if not read:
        assert "controller state" in mn[0][1]


def test_state_get_set_serialize_replays_exactly(built):
    f = Fmu(built[1], "inst").instantiate()
    try:
        _init(f, PARAMS)
        steps(f, 0, 100)
        data = _serialize(f)
        first = steps(f, 100, 200)
        state = f.slave.deSerializeFMUstate(data)
        f.slave.setFMUstate(state)
        f.slave.freeFMUstate(state)
        assert steps(f, 100, 200) == first and first[0] != first[-1]
        assert data[:8] == b"SRFMUST1"
    finally:
        f.free()


def test_state_size_follows_n_rules_and_a_state_of_other_rules_restores(built):
    """The state holds [started, v2d, W_hat (n_rules x 3), mu_hat]: 8 bytes per entry more per
    rule; a state of an instance with 7 rules restored into one with 5 rebuilds the set-up and
    continues as the instance it came from; a damaged n_state is refused, naming the field."""
    a, b = Fmu(built[1], "a").instantiate(), Fmu(built[1], "b").instantiate()
    try:
        _init(a, PARAMS)
        _init(b)
        steps(a, 0, 100)
        steps(b, 0, 100)
        data_a, data_b = _serialize(a), _serialize(b)
        assert len(data_a) - len(data_b) == 8 * 3 * (7 - 5)
        want_a = steps(a, 100, 150)
        state = b.slave.deSerializeFMUstate(data_a)
        b.slave.setFMUstate(state)
        b.slave.freeFMUstate(state)
        assert steps(b, 100, 150) == want_a
        # n_state (after magic, version, identifier, GUID, n_vars) one entry short
        at = 8 + 4 + 4 + len(MODEL) + 4 + len(read_fmu(built[1]).guid) + 4
        n = int.from_bytes(data_a[at:at + 4], "little")
        assert n == 1 + 3 * (7 + 2)
        damaged = data_a[:at] + (n - 1).to_bytes(4, "little") + data_a[at + 4:]
        b.messages.clear()
        assert _deserialize_status(b, damaged) == ERROR
        assert b.messages[-1][1].startswith("b: fmi2DeSerializeFMUstate refused: field n_state: 27, this FMU's "
                                            "for the state's parameters is 28"), b.messages
        assert _deserialize_status(b, data_a[:-8]) == ERROR
    finally:
        a.free()
        b.free()


def test_two_instances_in_two_threads_equal_sequential(built):
    def job(out, params, name):
        out.append(run(built[1], params, n=300, name=name)[0])

    sequential = []
    job(sequential, None, "s0")
    job(sequential, PARAMS, "s1")
    parallel = [[], []]
    threads = [threading.Thread(target=job, args=(parallel[i], p, f"p{i}")) for i, p in enumerate((None, PARAMS))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert np.array_equal(parallel[0][0], sequential[0]) and np.array_equal(parallel[1][0], sequential[1])
    assert not np.array_equal(sequential[0], sequential[1])


@pytest.mark.parametrize("model", [MODEL, FAST])
def test_binary_needs_only_libc_and_libm_and_exports_only_fmi2(built, model, tmp_path):
    import re
    if shutil.which("readelf") is None:
        pytest.skip("readelf not installed")
    lib = _unzip(built[1].with_name(f"{model}.fmu"), tmp_path / model) / "binaries" / "linux64" / f"{model}.so"
    dyn = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True, check=True).stdout
    assert sorted(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dyn)) == ["libc.so.6", "libm.so.6"]
    syms = subprocess.run(["readelf", "--dyn-syms", "-W", str(lib)], capture_output=True, text=True, check=True).stdout
    exported = {line.split()[-1] for line in syms.splitlines()
                if " GLOBAL " in line and " UND " not in line and line.split()[-1].startswith(("fmi", "sr_"))}
    assert exported and all(s.startswith("fmi2") for s in exported), exported


INPUTS = {"q0": -0.8, "q1": 1.7, "q2": 1.3, "dq0": 0.01, "dq1": -0.2, "dq2": -1.5, "qd0": -0.785, "qd1": 1.57,
          "qd2": 1.047, "dqd0": 0.0, "dqd1": 0.0, "dqd2": 0.0}


def _host_args(host, folder, md, n, params=None):
    vr = {v.name: v.valueReference for v in md.modelVariables}
    params = f"i{vr['n_rules']}=7,{vr['l1']}=1.3" if params is None else params
    inputs = ",".join(f"{vr[k]}={x!r}" for k, x in INPUTS.items())
    return [str(host), str(folder), md.coSimulation.modelIdentifier, md.guid, str(n), repr(H), params, inputs,
            ",".join(str(vr[o]) for o in OUTPUTS), "state"]


def _const_run(path, n):
    f = Fmu(path, "x").instantiate()
    try:
        f.initialize({"n_rules": 7, "l1": 1.3})
        out = []
        for k in range(n + 1):
            f.set(list(INPUTS), list(INPUTS.values()))
            out.append(f.get(OUTPUTS))
            if k < n:
                assert f.fmi2DoStep(f.component, k * H, H, 1) == OK
        return np.array(out)
    finally:
        f.free()


def test_c_host_with_an_empty_environment_runs_the_native_controller(built, c_host, tmp_path):
    """env -i: instantiate, initialize (n_rules 7: a state larger than the default), 100 steps,
    state get/set/serialize/deserialize with both replays equal, terminate, free; exit 0; the
    rows equal the native FMU's through fmpy, the pythonfmu FMU's to the tolerance."""
    folder = _unzip(built[1], tmp_path / MODEL)
    res = subprocess.run(["env", "-i", *_host_args(c_host, folder, read_fmu(built[1]), 100)], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "both replays equal the run bitwise" in res.stderr
    rows = np.array([[float(x) for x in line.split()] for line in res.stdout.splitlines()])
    assert np.array_equal(rows[:, 1:], _const_run(built[1], 100))
    py = _const_run(built[0], 100)
    assert np.max(np.abs(rows[:, 1:] - py) / np.ptp(py, axis=0)) <= TOLERANCE
    assert np.array_equal(rows[:, 0], np.arange(101) * H)


@pytest.mark.slow
def test_c_host_clean_under_valgrind(built, c_host, tmp_path):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not installed")
    folder = _unzip(built[1], tmp_path / MODEL)
    md = read_fmu(built[1])
    valgrind = ["env", "-i", shutil.which("valgrind"), "-q", "--error-exitcode=9", "--leak-check=full",
                "--errors-for-leak-kinds=definite,indirect,possible"]
    res = subprocess.run(valgrind + _host_args(c_host, folder, md, 20), capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "ERROR SUMMARY" not in res.stderr and "definitely lost" not in res.stderr
    vr = {v.name: v.valueReference for v in md.modelVariables}
    res = subprocess.run(valgrind + _host_args(c_host, folder, md, 20, f"i{vr['n_rules']}=0"), capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 1 and "initialization rejected: n_rules=0: must be an integer >= 1" in res.stderr, \
        res.stderr
    assert "lost" not in res.stderr and "Invalid" not in res.stderr, res.stderr


# ------------------------------------------------------------------ FastController
FAST_PARAMS = {"Q": 3.0, "R": 0.5, "l1": 1.3, "EI2": 70.0}


@pytest.mark.parametrize("params", [None, {"design": 1}, {"reschedule_interval": 0.02}, FAST_PARAMS])
def test_fast_outputs_agree_with_the_pythonfmu_controller_on_the_recorded_loop(fast, params):
    a, ma = run(fast[1], params, model=FAST)
    b, mb = run(fast[0], params, model=FAST)
    assert ma == mb and a.shape == b.shape == (510, 3)
    scale = np.ptp(b, axis=0)
    assert np.all(scale > 0)
    worst = np.max(np.abs(a - b) / scale)
    assert worst <= FAST_TOLERANCE, worst
    if params is None:
        assert worst > 0


def test_fast_too_large_step_warned_once_per_step_size_as_pythonfmu(fast):
    """1 ms is beyond the continuous design's largest held step (0.25 ms): one warning naming
    both; 2 ms another; back to 1 ms (and 1 ms jittered by an ulp, as libcosim does): none;
    0.1 ms (within the limit): none. The same texts as the pythonfmu FMU's, and the same again
    after a state restore (the warned sizes are the instance's)."""
    hs = [1e-3] * 3 + [2e-3] * 2 + [1e-3, math.nextafter(1e-3, 1.0), 1e-4, 2e-3]

    def go(path):
        names, outputs, rows = history(FAST)
        f = Fmu(path, "inst").instantiate()
        try:
            f.initialize({})
            s = f.slave.getFMUstate()
            t, statuses = 0.0, []
            for k, h in enumerate(hs + hs):
                if k == len(hs):
                    f.slave.setFMUstate(s)
                    t = 0.0
                f.set(names, list(rows[k % len(rows)]))
                statuses.append(f.fmi2DoStep(f.component, t, h, 1))
                t += h
            f.slave.freeFMUstate(s)
            return statuses, list(f.messages)
        finally:
            f.free()
    (sn, mn), (sp, mp) = go(fast[1]), go(fast[0])
    assert mn == mp and sn == sp, (mn, mp)
    assert [m for _, m in mn] == [
        f"inst: communication step {h:g} s at t={t:g} is beyond 0.00025 s, the largest step the continuous LQR's fast "
        "subsystem tolerates when its output is held over a step: expect divergence or torque chatter (use a "
        f"shorter step, or design=1 with sample_period={h:g})" for h, t in ((1e-3, 0.0), (2e-3, 3e-3))]


def test_fast_state_round_trip_with_rescheduling(fast):
    """The gain in force, its schedule and the step limit are the state: a state taken between
    two reschedules (every 20 ms) replays the next 150 steps bitwise, reschedules included;
    into an instance of other parameters too (its set-up rebuilt)."""
    params = {"reschedule_interval": 0.02, "design": 1}
    a, b = Fmu(fast[1], "a").instantiate(), Fmu(fast[1], "b").instantiate()
    try:
        a.initialize(params)
        b.initialize(FAST_PARAMS)
        steps(a, 0, 105, model=FAST)
        data = _serialize(a)
        want = steps(a, 105, 255, model=FAST)
        state = a.slave.deSerializeFMUstate(data)
        a.slave.setFMUstate(state)
        a.slave.freeFMUstate(state)
        assert steps(a, 105, 255, model=FAST) == want
        state = b.slave.deSerializeFMUstate(data)
        b.slave.setFMUstate(state)
        b.slave.freeFMUstate(state)
        assert steps(b, 105, 255, model=FAST) == want
        py = run(fast[0], params, n=255, model=FAST)[0][105:]
        assert np.max(np.abs(np.array(want) - py) / np.ptp(py, axis=0)) <= FAST_TOLERANCE
        assert _deserialize_status(b, data[:-8]) == ERROR
    finally:
        a.free()
        b.free()


@pytest.mark.slow
def test_fast_c_host_with_an_empty_environment_and_under_valgrind(fast, c_host, tmp_path):
    """env -i: the C host runs the native FastController (rescheduled every 10 ms, the state
    round trip included), exit 0, rows equal fmpy's of the native FMU and the pythonfmu FMU's to
    the tolerance; under valgrind, clean (leaks included), and a refused initialization too."""
    folder = _unzip(fast[1], tmp_path / FAST)
    md = read_fmu(fast[1])
    vr = {v.name: v.valueReference for v in md.modelVariables}
    names, outputs, rows = history(FAST)
    inputs = {k: float(x) for k, x in zip(names, rows[20])}
    params = f"{vr['reschedule_interval']}=0.01,{vr['EI1']}=60.0,i{vr['design']}=1"

    def args(n, p=params):
        return [str(c_host), str(folder), md.coSimulation.modelIdentifier, md.guid, str(n), repr(H), p,
                ",".join(f"{vr[k]}={x!r}" for k, x in inputs.items()), ",".join(str(vr[o]) for o in outputs), "state"]

    def fmpy_run(path):
        f = Fmu(path, "x").instantiate()
        try:
            f.initialize({"reschedule_interval": 0.01, "EI1": 60.0, "design": 1})
            out = []
            for k in range(101):
                f.set(list(inputs), list(inputs.values()))
                out.append(f.get(outputs))
                if k < 100:
                    assert f.fmi2DoStep(f.component, k * H, H, 1) == OK
            return np.array(out)
        finally:
            f.free()
    res = subprocess.run(["env", "-i", *args(100)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "both replays equal the run bitwise" in res.stderr
    got = np.array([[float(x) for x in line.split()] for line in res.stdout.splitlines()])
    assert np.array_equal(got[:, 1:], fmpy_run(fast[1]))
    py = fmpy_run(fast[0])        # (inputs held: the outputs change only at reschedules; of max|tau_f|)
    assert np.max(np.abs(got[:, 1:] - py)) <= FAST_TOLERANCE * np.max(np.abs(py))
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not installed")
    valgrind = ["env", "-i", shutil.which("valgrind"), "-q", "--error-exitcode=9", "--leak-check=full",
                "--errors-for-leak-kinds=definite,indirect,possible"]
    res = subprocess.run(valgrind + args(20), capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "ERROR SUMMARY" not in res.stderr and "definitely lost" not in res.stderr
    res = subprocess.run(valgrind + args(20, f"{vr['R']}=0.0"), capture_output=True, text=True, timeout=600)
    assert res.returncode == 1 and "initialization rejected: R: must be positive definite" in res.stderr, res.stderr
    assert "lost" not in res.stderr and "Invalid" not in res.stderr, res.stderr
