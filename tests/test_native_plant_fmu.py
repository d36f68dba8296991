"""The native SpaceRobotPlant FMU (fmus/native/models/plant.c, built by fmus/native_build.py)
against the pythonfmu one (fmus/plant_fmu.py with its compiled kernel).

Tolerance: both step the state with the same kernel (plant/kernel.c's sr_plant_step, the same
flags), but the native FMU's tensors, inertias and stiffnesses come from the C set-up
(fmus/native/plant_setup.c), which agrees with numpy's to about 1e-15 relative, not bitwise.
Measured on the validation kit's torque pulses (0.3 s) at 1 ms, 50 us and 2 ms, default and
non-default parameters: at most 1.4e-12 of each output's range (8.8e-12 absolute, on a modal
velocity). The tests allow 1e-10 of the range (70x the worst measured, 10x inside the
validation kit's 1e-9). Messages are compared as texts (the values in them at the digits the
pythonfmu FMU prints; where it prints a full repr of a diverging state, to 1e-9 relative); the
status differs only where pythonfmu can only say fmi2Fatal.
"""
from __future__ import annotations

import math
import re
import shutil
import subprocess
import threading

import numpy as np
import pytest

from fmus import native_build
from orchestrator.fmu import Fmu, read_fmu
from plant import native
from tests.test_native_fmus import REPO, _unzip, assert_same_model_description, c_host  # noqa: F401 (a fixture)

pytestmark = pytest.mark.fmu

MODEL = "SpaceRobotPlant"
OK, WARNING, DISCARD, ERROR, FATAL = range(5)
H = 1e-3
TOLERANCE = 1e-10          # of each output's range (module docstring)
PARAMS = {"zeta_xi1_1": 0.01, "zeta_chi": 0.02, "hub_mass1": 0.3, "hub_inertia2": 0.01, "l1": 1.2, "q1_start": 0.4,
          "dxi1_1_start": 0.001}


@pytest.fixture(scope="module")
def built(native_builds):
    """(the pythonfmu plant, the native FMI 2.0 plant made from it): the session's build
    (tests/conftest.py `native_builds`)."""
    return native_builds / "fmus" / f"{MODEL}.fmu", native_builds / "fmus" / "native" / f"{MODEL}.fmu"


def pulses(path):
    from orchestrator.validation.signals import plant_inputs
    return plant_inputs(read_fmu(path)).values


def run(path, params=None, h=H, inputs=None, name="x", n=None):
    """Outputs at every communication point (inputs set first: the validation kit's torque
    pulses by default), and the messages."""
    inputs = pulses(path) if inputs is None else inputs
    n = len(inputs) - 1 if n is None else n
    f = Fmu(path, name).instantiate()
    try:
        f.initialize(params or {})
        rows = []
        for k in range(n + 1):
            f.set(f.inputs, list(inputs[k % len(inputs)]))
            rows.append(f.get())
            if k < n:
                assert f.fmi2DoStep(f.component, k * h, h, 1) == OK, f.messages
        return np.array(rows), f.messages
    finally:
        f.free()


def test_fmpy_validate_passes(built):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(built[1])) == []


def test_model_description_is_the_pythonfmu_ones_field_by_field(built):
    assert_same_model_description(built[0], built[1], MODEL)


@pytest.mark.parametrize("params,h", [(None, H), (None, 5e-5), (PARAMS, H), (PARAMS, 2e-3)])
def test_outputs_agree_with_the_pythonfmu_plant(built, params, h):
    a, ma = run(built[1], params, h)
    b, mb = run(built[0], params, h)
    assert ma == mb == [] and a.shape == b.shape == (301, 18)
    scale = np.ptp(b, axis=0)
    assert np.all(scale > 0)
    worst = np.max(np.abs(a - b) / scale)
    assert worst <= TOLERANCE, worst
    assert np.array_equal(a[0, :16], b[0, :16])     # the start state (its invariants: to the tolerance)
    if params is None and h == H:              # really not bitwise (if it were: tighten the docstring)
        assert worst > 0


def test_validate_against_the_pythonfmu_reference(built, tmp_path):
    """`spacerobot validate`'s check (orchestrator/validation, its 1e-9-of-range tolerance) of
    the native plant against a reference the validation kit makes from the pythonfmu FMU (its
    numpy path) on the kit's torque pulses; through the command line too."""
    from orchestrator.validation import check, make_reference
    from orchestrator.validation.signals import plant_inputs
    md = read_fmu(built[0])
    ref = make_reference(built[0], md, plant_inputs(md), "plant_pulses", {}, {"test": True})
    folder = tmp_path / "reference"
    folder.mkdir()
    for name, text in ref.files().items():
        (folder / name).write_text(text)
    assert check(built[1], reference_dir=folder).passed
    res = subprocess.run([str(REPO / ".venv" / "bin" / "spacerobot"), "validate", str(built[1]), "--reference",
                          str(folder)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr


def test_initialization_mode_outputs_as_pythonfmu(built):
    """Outputs read in initialization mode follow the start values set there (the state
    exactly, the invariants to the tolerance); invalid parameters give the same warning."""
    def preview(f):
        f.enter_initialization()
        f.set_parameters({"q1_start": 0.3, "dxi2_1_start": 0.01})
        first = list(f.get())
        f.set_parameters({"l1": -1.0})
        f.get()
        return first
    (a, ma), (b, mb) = (_statuses(path, preview) for path in (built[1], built[0]))
    assert a[:16] == b[:16] and a[1] == 0.3 and a[13] == 0.01
    assert math.isclose(a[16], b[16], rel_tol=1e-12) and math.isclose(a[17], b[17], rel_tol=1e-12)
    assert ma == mb[:1] == [(WARNING, "inst: outputs not computable yet: l1=-1.0: must be > 0")]


# ------------------------------------------------------------------ refusals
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


def _invalid_cases():
    from tests.test_robustness import INVALID_ROWS, _expand
    from plant import table1
    from plant.setup import plant_fmu_table
    names = [e.name for e in plant_fmu_table(table1.MODES)]
    cases = [(p, v, message.format(p=p, v=v)) for rows, values, message in INVALID_ROWS[MODEL]
             for p in _expand(rows, names) for v in values]
    # beyond the rows: non-finite, the magnitude limits, the substep rate (needs the set-up)
    cases += [("l0", math.nan, None), ("EI2", math.inf, None), ("l1", 1e13, None), ("rho2", 1e300, None),
              ("substep_fraction", 1e-300, None), ("substep_fraction", 1e-6, None)]
    return cases


def test_invalid_parameters_refused_as_pythonfmu_does(built):
    """Every plant row of tests/test_robustness.py INVALID_ROWS (and a few more): the same
    message, initialization rejected, every doStep Discard."""
    def script(params):
        def go(f):
            _init(f, params)
            return f.fmi2DoStep(f.component, 0.0, H, 1), f.fmi2DoStep(f.component, 0.0, H, 1)
        return go
    cases = _invalid_cases()
    assert len(cases) > 40
    for p, v, reason in cases:
        (sn, mn), (sp, mp) = (_statuses(path, script({p: v})) for path in (built[1], built[0]))
        assert sn == sp == (DISCARD, DISCARD), (p, v)
        texts = [t for s, t in mn if s >= ERROR]
        assert texts == [t for s, t in mp if s >= ERROR], (p, v)
        assert texts[0].startswith(f"inst: initialization rejected: {p}={v!r}: "), texts[0]
        if reason is not None:
            assert texts[0] == f"inst: initialization rejected: {reason}"
        assert texts[1].startswith("inst: doStep refused (initialization rejected: ")


def _diverge(path, params, torque, n=400, h=H):
    f = Fmu(path, "inst").instantiate()
    try:
        _init(f, params)
        f.set(f.inputs, torque)
        for k in range(n):
            st = f.fmi2DoStep(f.component, k * h, h, 1)
            if st != OK:
                break
        return (k, st, f.fmi2DoStep(f.component, (k + 1) * h, h, 1)), [t for s, t in f.messages if s >= ERROR]
    finally:
        f.free()


def test_beyond_the_deflection_bound_fails_as_pythonfmu_does(built):
    sn, mn = _diverge(built[1], {}, [0.0, 400.0, -300.0])
    sp, mp = _diverge(built[0], {}, [0.0, 400.0, -300.0])
    assert sn == sp and sn[1:] == (DISCARD, DISCARD)
    assert mn == mp and len(mn) == 2
    assert re.match(r"inst: xi\d_\d=\S+ m at t=\S+: beyond the small-deflection bound \S+ m \(deflection_limit x "
                    r"length\); the closed loop has diverged \(communication step 0.001 too large\?\)$", mn[0]), mn[0]
    assert mn[1] == f"inst: doStep after an earlier failure ({mn[0][len('inst: '):]})"


def test_beyond_the_divergence_limit_fails_as_pythonfmu_does(built):
    """A joint rate beyond the 1e6 divergence limit (a 1 ns step, so that the step itself
    stays sane): the message carries repr of the diverged state (equal to 1e-9 relative, the
    module docstring; measured: equal)."""
    sn, mn = _diverge(built[1], {"dq1_start": -1.5e6}, [0.0, 0.0, 0.0], n=5, h=1e-9)
    sp, mp = _diverge(built[0], {"dq1_start": -1.5e6}, [0.0, 0.0, 0.0], n=5, h=1e-9)
    assert sn == sp == (0, DISCARD, DISCARD)
    pattern = (r"inst: plant state diverged: (\w+)=(\S+) at t=(\S+) \(communication step 1e-09 too large for the "
               r"closed loop\?\)$")
    a, b = re.match(pattern, mn[0]), re.match(pattern, mp[0])
    assert a and b, (mn, mp)
    assert (a.group(1), a.group(3)) == (b.group(1), b.group(3)) == ("dq1", "1e-09")
    assert math.isclose(float(a.group(2)), float(b.group(2)), rel_tol=1e-9)


def test_mass_matrix_failure_within_a_step_fails_as_pythonfmu_does(built):
    """Torques beyond any actuator: the state blows up within the step and the Cholesky
    factorization of the mass matrix fails (the kernel's info > 0)."""
    torque = [0.0, 1e7, -1e7]
    sn, mn = _diverge(built[1], {}, torque)
    sp, mp = _diverge(built[0], {}, torque)
    assert sn == sp == (0, DISCARD, DISCARD) and mn == mp
    assert mn[0] == ("inst: plant state diverged between t=0.0 and t=0.001 (mass matrix not positive definite "
                     "(Cholesky pivot 0)) under the torques tau0=0, tau1=1e+07, tau2=-1e+07 (communication step 0.001 "
                     "too large for the closed loop, or torques beyond any actuator?)")


def test_substep_count_beyond_the_kernel_int_refused(built):
    """PlantIntegrator.substeps' ValueError, as fmus/base.py reports it (the pythonfmu FMU also
    logs the traceback: the native one has none)."""
    def script(f):
        _init(f)
        return f.fmi2DoStep(f.component, 0.0, 1e6, 1), f.fmi2DoStep(f.component, 0.0, H, 1)
    (sn, mn), (sp, mp) = (_statuses(path, script) for path in (built[1], built[0]))
    assert sn == sp == (DISCARD, DISCARD)
    texts = [t for s, t in mn if s >= ERROR]
    assert texts[0].startswith("inst: ValueError: communication step 1000000.0 needs ")
    assert texts[0].endswith("more than the kernel's 2147483647: use a smaller step at t=0.0")
    assert texts[0] in [t for _, t in mp]


# ------------------------------------------------------------------ state, threads, binary, C host
def test_state_get_set_serialize_replays_exactly(built):
    inputs = pulses(built[1])
    f = Fmu(built[1], "inst").instantiate()
    try:
        _init(f, PARAMS)

        def steps(k0, k1):
            out = []
            for k in range(k0, k1):
                f.set(f.inputs, list(inputs[k]))
                out.append(list(f.get()))
                assert f.fmi2DoStep(f.component, k * H, H, 1) == OK
            return out
        steps(0, 100)
        s = f.slave.getFMUstate()
        data = bytes(f.slave.serializeFMUstate(s))
        f.slave.freeFMUstate(s)
        first = steps(100, 200)
        state = f.slave.deSerializeFMUstate(data)
        f.slave.setFMUstate(state)
        f.slave.freeFMUstate(state)
        assert steps(100, 200) == first and first[0] != first[-1]
        assert data[:8] == b"SRFMUST1"
    finally:
        f.free()


def test_invariants_computed_when_read_equal_reading_them_every_step(built):
    """The energy and angular momentum are computed only when read (plant.c `lazy`, model.h):
    read once after 50 steps that read only the state, and from an FMU state saved before they
    were read (restored into another instance), they are bitwise those of an instance that read
    every output at every step."""
    inputs = pulses(built[1])
    every, _ = run(built[1], n=50)
    f, g = Fmu(built[1], "lazy").instantiate(), Fmu(built[1], "restored").instantiate()
    try:
        f.initialize()
        g.initialize()
        state_only = [n for n in f.outputs if n not in ("energy", "angular_momentum")]
        for k in range(50):
            f.set(f.inputs, list(inputs[k]))
            f.get(state_only)
            assert f.fmi2DoStep(f.component, k * H, H, 1) == OK
        f.set(f.inputs, list(inputs[50]))
        s = f.slave.getFMUstate()
        state = g.slave.deSerializeFMUstate(bytes(f.slave.serializeFMUstate(s)))
        f.slave.freeFMUstate(s)
        g.slave.setFMUstate(state)
        g.slave.freeFMUstate(state)
        assert f.get().tobytes() == every[50].tobytes()
        assert g.get().tobytes() == every[50].tobytes()
        assert every[50][f.outputs.index("energy")] != every[0][f.outputs.index("energy")]
    finally:
        f.free()
        g.free()


def test_state_of_other_parameters_rebuilds_the_set_up(built):
    """A state taken from an instance with other parameters (l1, damping, hubs): restoring it
    rebuilds the set-up (fmi2SetFMUstate skips that only for the instance's own parameters),
    and the run continues as the instance it came from; restoring the instance's own state
    after it goes back."""
    inputs = pulses(built[1])

    def steps(f, k0, k1):
        out = []
        for k in range(k0, k1):
            f.set(f.inputs, list(inputs[k]))
            out.append(list(f.get()))
            assert f.fmi2DoStep(f.component, k * H, H, 1) == OK
        return out
    a, b = Fmu(built[1], "a").instantiate(), Fmu(built[1], "b").instantiate()
    try:
        _init(a, PARAMS)
        _init(b)
        steps(a, 0, 100)
        steps(b, 0, 100)
        sa, sb = a.slave.getFMUstate(), b.slave.getFMUstate()
        data_a, data_b = bytes(a.slave.serializeFMUstate(sa)), bytes(b.slave.serializeFMUstate(sb))
        want_a, want_b = steps(a, 100, 150), steps(b, 100, 150)
        state = b.slave.deSerializeFMUstate(data_a)
        b.slave.setFMUstate(state)
        b.slave.freeFMUstate(state)
        assert steps(b, 100, 150) == want_a
        b.slave.setFMUstate(sb)
        assert steps(b, 100, 150) == want_b and want_a != want_b
        a.slave.freeFMUstate(sa)
        b.slave.freeFMUstate(sb)
        assert data_a != data_b
    finally:
        a.free()
        b.free()


def test_two_instances_in_two_threads_equal_sequential(built):
    base = pulses(built[1])

    def job(out, scale):
        out.append(run(built[1], inputs=scale * base, name=f"i{scale}", n=1500)[0])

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


def test_binary_needs_only_libc_and_libm_and_exports_only_fmi2(built, tmp_path):
    if shutil.which("readelf") is None:
        pytest.skip("readelf not installed")
    lib = _unzip(built[1], tmp_path / MODEL) / "binaries" / "linux64" / f"{MODEL}.so"
    dyn = subprocess.run(["readelf", "-d", str(lib)], capture_output=True, text=True, check=True).stdout
    assert sorted(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", dyn)) == ["libc.so.6", "libm.so.6"]
    syms = subprocess.run(["readelf", "--dyn-syms", "-W", str(lib)], capture_output=True, text=True, check=True).stdout
    exported = {line.split()[-1] for line in syms.splitlines()
                if " GLOBAL " in line and " UND " not in line and line.split()[-1].startswith(("fmi", "sr_"))}
    assert exported and all(s.startswith("fmi2") for s in exported), exported


TORQUE = (0.5, 2.0, -1.0)


def _host_args(host, folder, md, n, params=None):
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    params = f"{vr['l1']}=1.2,{vr['zeta_xi1_1']}=0.01" if params is None else params
    inputs = ",".join(f"{vr[f'tau{i}']}={x!r}" for i, x in enumerate(TORQUE))
    return [str(host), str(folder), md.coSimulation.modelIdentifier, md.guid, str(n), repr(H), params, inputs,
            ",".join(str(vr[o]) for o in outputs), "state"]


def test_c_host_with_an_empty_environment_runs_the_native_plant(built, c_host, tmp_path):
    """env -i: instantiate, initialize, 100 steps, state get/set/serialize/deserialize with both
    replays equal, terminate, free; exit 0; the rows equal the native FMU's through fmpy, and
    the pythonfmu FMU's to the tolerance."""
    folder = _unzip(built[1], tmp_path / MODEL)
    args = _host_args(c_host, folder, read_fmu(built[1]), 100)
    res = subprocess.run(["env", "-i", *args], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "both replays equal the run bitwise" in res.stderr
    rows = np.array([[float(x) for x in line.split()] for line in res.stdout.splitlines()])
    params = {"l1": 1.2, "zeta_xi1_1": 0.01}
    want, _ = run(built[1], params, inputs=np.array([TORQUE]), n=100)
    assert np.array_equal(rows[:, 1:], want)
    py, _ = run(built[0], params, inputs=np.array([TORQUE]), n=100)
    assert np.max(np.abs(rows[:, 1:] - py) / np.ptp(py, axis=0)) <= TOLERANCE
    assert np.array_equal(rows[:, 0], np.arange(101) * H)


@pytest.mark.slow
def test_c_host_clean_under_valgrind(built, c_host, tmp_path):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not installed")
    folder = _unzip(built[1], tmp_path / MODEL)
    md = read_fmu(built[1])
    args = _host_args(c_host, folder, md, 20)
    valgrind = ["env", "-i", shutil.which("valgrind"), "-q", "--error-exitcode=9", "--leak-check=full",
                "--errors-for-leak-kinds=definite,indirect,possible"]
    res = subprocess.run(valgrind + args, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "ERROR SUMMARY" not in res.stderr and "definitely lost" not in res.stderr
    # a refused initialization: the host stops at the Discard (exit 1), nothing lost
    bad = f"{md.modelVariables[[v.name for v in md.modelVariables].index('l1')].valueReference}=-1.0"
    res = subprocess.run(valgrind + _host_args(c_host, folder, md, 20, bad), capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 1 and "initialization rejected: l1=-1.0: must be > 0" in res.stderr, res.stderr
    assert "lost" not in res.stderr and "Invalid" not in res.stderr, res.stderr
