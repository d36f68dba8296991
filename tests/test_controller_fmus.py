"""Component-level validation of the controller FMUs through fmpy: each agrees with the pure
code it wraps, its outputs are direct feedthrough (no hidden delay), it is well formed."""
import ast
import gc
import shutil
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from controllers.dead_zone import DeadZoneParameters, actuator_output
from controllers.dsc import SlowController, SlowControllerParameters
from controllers.lqr import FastController
from controllers.reference import Reference, ReferenceParameters
from fmus.registry import FMUS
from plant import table1
from tests.fmu_runner import FmuDriver, open_fmu

REPO = Path(__file__).resolve().parent.parent
ALL_FMUS = [e.model for e in FMUS]


@pytest.mark.parametrize("name", ALL_FMUS)
def test_every_fmu_validates(fmu_dir, name):
    assert validate_fmu(str(fmu_dir / f"{name}.fmu")) == []


@pytest.mark.parametrize("name", ALL_FMUS)
def test_model_description_complete(fmu_dir, name):
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    inputs = {v for v in md.modelVariables if v.causality == "input"}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit, v.name
    for out in md.outputs:
        deps = set(out.dependencies)
        # controllers and actuator: every output depends on exactly its inputs; plant/reference: none
        assert deps == (inputs if name not in ("SpaceRobotPlant", "Reference") else set()), out.variable.name
    assert md.defaultExperiment is not None
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


def test_table1_defaults_are_parameters(fmu_dir):
    start = lambda fmu, var: float({v.name: v for v in read_model_description(str(fmu_dir / f"{fmu}.fmu")).modelVariables}[var].start)
    assert start("SlowController", "c1") == table1.C1 and start("SlowController", "c2") == table1.C2
    assert start("SlowController", "beta1") == table1.BETA1 and start("SlowController", "beta2") == table1.BETA2
    assert start("SlowController", "lambda1") == table1.LAMBDA1 and start("SlowController", "lambda2") == table1.LAMBDA2
    assert start("SlowController", "n_rules") == table1.N_RULES
    assert start("FastController", "Q") == table1.LQR_Q and start("FastController", "R") == table1.LQR_R
    for i in range(3):
        assert start("Reference", f"q_desired{i}") == table1.Q_DESIRED[i]


# Both paths an FMU carries: the compiled kernel (default) and the numpy reference.
KERNEL_PATHS = pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])


@KERNEL_PATHS
@pytest.mark.parametrize("arrangement", [0, 1])
def test_dead_zone_actuator_static_map(fmu_dir, arrangement, compiled):
    """Points in every region and exactly on the boundaries; equals the pure map to 1e-15
    (identical arithmetic); the base channel passes through."""
    pure = DeadZoneParameters(arrangement=("slow_command", "joint_command")[arrangement])
    bl, br = pure.b_l[0], pure.b_r[0]
    cases = [(-20.0, 0.0), (bl, 0.0), (0.5 * bl, 0.0), (0.0, 0.0), (0.5 * br, 0.0), (br, 0.0), (20.0, 0.0),
             (3.0, 3.0), (-3.0, -3.0), (br - 1.0, 2.0), (bl + 1.0, -2.0)]
    with open_fmu(fmu_dir / "DeadZoneActuator.fmu", parameters={"arrangement": arrangement,
                                                                "compiled_kernels": compiled}) as (s, vr):
        tau_out = [vr[f"tau{i}"] for i in range(3)]
        tau_in = [vr[f"tau_c{i}"] for i in range(3)] + [vr[f"tau_f{i}"] for i in range(3)]
        for tc, tf in cases:
            tau_c = np.array([tc, tc, -tc])
            tau_f = np.array([tf, tf, tf])
            s.setReal(tau_in, list(tau_c) + list(tau_f))
            got = np.array(s.getReal(tau_out))        # read right after set: direct feedthrough
            want = actuator_output(tau_c, tau_f, pure)
            assert np.allclose(got, want, rtol=0, atol=1e-15), (tc, tf, got, want)
            assert got[0] == tc + tf                   # the base channel has no dead zone


def test_reference_profiles(fmu_dir):
    for profile in (0, 1):
        pure = Reference(ReferenceParameters(profile=("constant", "quintic")[profile], duration=2.0))
        with open_fmu(fmu_dir / "Reference.fmu", parameters={"profile": profile, "duration": 2.0}) as (s, vr):
            names = [f"{p}{i}" for p in ("qd", "dqd", "ddqd") for i in range(3)]
            h = 0.1
            for k in range(30):
                got = np.array(s.getReal([vr[n] for n in names]))
                want = np.concatenate(pure.at(k * h))
                assert np.allclose(got, want, rtol=0, atol=1e-14), (profile, k)
                s.doStep(k * h, h)


def _fmu_set(s, vr, names, values):
    s.setReal([vr[n] for n in names], [float(v) for v in values])


@KERNEL_PATHS
def test_slow_controller_matches_pure_code(fmu_dir, compiled):
    """Inputs held over each step: outputs after every step equal the pure controller's
    output after the same exact updates (same arithmetic, so to round-off, 1e-12)."""
    rng = np.random.default_rng(11)
    for use_afa in (True, False):
        ctrl = SlowController(SlowControllerParameters(use_approximator=use_afa))
        in_names = [f"{p}{i}" for p in ("q", "dq", "qd", "dqd") for i in range(3)]
        with open_fmu(fmu_dir / "SlowController.fmu", parameters={"use_approximator": use_afa,
                                                                  "compiled_kernels": compiled}) as (s, vr):
            out = [vr[f"tau_c{i}"] for i in range(3)]
            state = None
            h = 1e-3
            q = np.array(table1.Q_INITIAL)
            for k in range(50):
                q = q + 0.01 * rng.normal(size=3)
                dq = rng.normal(size=3)
                qd, dqd = np.array(table1.Q_DESIRED), np.zeros(3)
                _fmu_set(s, vr, in_names, np.concatenate([q, dq, qd, dqd]))
                if state is None:
                    state = ctrl.initial_state(q, dq, qd, dqd)
                got = np.array(s.getReal(out))
                want = ctrl.output(state, q, dq, qd, dqd)
                assert np.allclose(got, want, rtol=1e-12, atol=1e-12), (use_afa, k, got, want)
                s.doStep(k * h, h)
                state = ctrl.update(state, q, dq, qd, dqd, h)


@KERNEL_PATHS
def test_fast_controller_matches_pure_code(fmu_dir, compiled):
    rng = np.random.default_rng(12)
    ctrl = FastController()
    names = ["q0", "q1", "q2", "xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi"]
    in_names = names + ["d" + n for n in names] + [f"tau_c{i}" for i in range(3)]
    with open_fmu(fmu_dir / "FastController.fmu", parameters={"compiled_kernels": compiled}) as (s, vr):
        out = [vr[f"tau_f{i}"] for i in range(3)]
        for k in range(20):
            x = np.concatenate([np.array(table1.Q_DESIRED) + 0.2 * rng.normal(size=3), 0.01 * rng.normal(size=5)])
            v = 0.3 * rng.normal(size=8)
            tau_c = 10 * rng.normal(size=3)
            _fmu_set(s, vr, in_names, np.concatenate([x, v, tau_c]))
            got = np.array(s.getReal(out))
            want = ctrl.output(x[:3], v[:3], x[3:], v[3:], tau_c)
            assert np.allclose(got, want, rtol=1e-12, atol=1e-9), (k, got, want)
            s.doStep(k * 1e-3, 1e-3)


def test_direct_feedthrough_has_no_delay(fmu_dir):
    """Set an input, read the output at the same communication point: it already reflects
    the new input (docs/conventions.md: no hidden one-step delay)."""
    with open_fmu(fmu_dir / "DeadZoneActuator.fmu") as (s, vr):
        s.setReal([vr["tau_c0"]], [1.0])
        assert s.getReal([vr["tau0"]])[0] == 1.0
        s.setReal([vr["tau_c0"]], [2.5])
        assert s.getReal([vr["tau0"]])[0] == 2.5


def test_reinstantiation_in_one_process(fmu_dir):
    """pythonfmu 0.7 regression: the same FMU instantiated and freed 100 times in one process
    (this crashed the host at the third instantiation before the launcher guard)."""
    from fmpy import extract
    from orchestrator.fmu import Fmu
    path = fmu_dir / "DeadZoneActuator.fmu"
    md = read_model_description(str(path))
    unzip = extract(str(path))
    try:
        for i in range(100):
            f = Fmu(path, f"i{i}", md=md, unzip=unzip).instantiate()      # the one FMU driver
            f.initialize()
            f.set(["tau_c1"], [10.0])
            assert f.get(["tau1"])[0] == pytest.approx(5.0)    # 10 - b_r with unit slope
            f.slave.doStep(0.0, 1e-3)
            assert f.free() is None
            if i % 20 == 0:
                gc.collect()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)


def test_all_fmus_in_one_process(fmu_dir):
    """Five FMUs at once in one interpreter: each uses its own bundled package."""
    import sys
    from contextlib import ExitStack
    with ExitStack() as stack:
        opened = [stack.enter_context(open_fmu(fmu_dir / f"{n}.fmu", instance_name=n)) for n in ALL_FMUS]
        bundles = sorted(m for m in sys.modules if m.startswith("srfmu_") and m.count(".") == 0)
        assert bundles == sorted(f"srfmu_{n.lower()}" for n in ALL_FMUS)
        for s, vr in opened:
            s.doStep(0.0, 1e-3)


def test_pure_layers_import_no_fmi():
    """plant/ and controllers/ are pure numerics: no pythonfmu, no fmpy."""
    for folder in ("plant", "controllers"):
        for path in (REPO / folder).rglob("*.py"):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module:
                    names = [node.module]
                for n in names:
                    assert not n.split(".")[0] in ("pythonfmu", "fmpy", "fmus", "orchestrator"), (path, n)


def test_bundled_imports_are_rewritable():
    """The builder rewrites `from plant ...` style imports; plain `import plant` cannot be."""
    from fmus.build import rewrite_imports
    for folder in ("plant", "controllers", "fmus"):
        for path in (REPO / folder).rglob("*.py"):
            rewrite_imports(path.read_text(), "pkg", str(path))       # raises on a plain import


@pytest.mark.parametrize("name", ["practical_wAFA", "practical_woAFA"])
def test_controllers_design_on_the_plant_bound_in_the_scenario(ssp_dir, name):
    """The FastController and SlowController of a practical scenario, with the parameters its SSP
    binds, give the outputs of the controllers designed in-process on the hub plant (0.05 kg m^2
    per joint, written here independently of the scenario code), and not those designed on the
    hub-free plant: a controller that modelled another plant than the one bound would fail."""
    from controllers.lqr import FastControllerParameters
    from orchestrator import scenarios
    from plant.parameters import PlantParameters
    spec = scenarios.load(name, ssp_dir)
    hub = PlantParameters(hub_inertia=(0.05, 0.05))
    fast = {p: FastController(FastControllerParameters(design="discrete", sample_period=1e-3, R=30.0, plant=plant))
            for p, plant in (("hub", hub), ("paper", PlantParameters()))}
    slow = {p: SlowController(SlowControllerParameters(use_approximator=name.endswith("_wAFA"), plant=plant))
            for p, plant in (("hub", hub), ("paper", PlantParameters()))}
    rng = np.random.default_rng(13)
    names = ["q0", "q1", "q2", "xi1_1", "xi1_2", "xi2_1", "xi2_2", "chi"]
    with open_fmu(spec.components["fast_controller"], parameters=spec.parameters["fast_controller"]) as (s, vr):
        for _ in range(10):
            x = np.r_[np.array(table1.Q_DESIRED) + 0.2 * rng.normal(size=3), 0.01 * rng.normal(size=5)]
            v, tau_c = 0.3 * rng.normal(size=8), 10 * rng.normal(size=3)
            _fmu_set(s, vr, names + ["d" + n for n in names] + [f"tau_c{i}" for i in range(3)], np.r_[x, v, tau_c])
            got = np.array(s.getReal([vr[f"tau_f{i}"] for i in range(3)]))
            want = {p: f.output(x[:3], v[:3], x[3:], v[3:], tau_c) for p, f in fast.items()}
            assert np.allclose(got, want["hub"], rtol=1e-10, atol=1e-10), (got, want["hub"])
            assert not np.allclose(got, want["paper"], rtol=1e-3, atol=1e-6)
    in_names = [f"{p}{i}" for p in ("q", "dq", "qd", "dqd") for i in range(3)]
    with open_fmu(spec.components["slow_controller"], parameters=spec.parameters["slow_controller"]) as (s, vr):
        # the second point's inputs differ from the first's: v2d' != 0, so M_ss_hat (where the
        # hub inertia enters; h_ss does not see a constant inertia) shapes tau_c
        q, dq, qd, z = np.array(table1.Q_INITIAL), rng.normal(size=3), np.array(table1.Q_DESIRED), np.zeros(3)
        q2, dq2 = q + 0.01, dq + 0.5
        _fmu_set(s, vr, in_names, np.r_[q, dq, qd, z])
        s.getReal([vr["tau_c0"]])
        s.doStep(0.0, 1e-3)
        _fmu_set(s, vr, in_names, np.r_[q2, dq2, qd, z])
        got = np.array(s.getReal([vr[f"tau_c{i}"] for i in range(3)]))
        want = {p: c.output(c.update(c.initial_state(q, dq, qd, z), q, dq, qd, z, 1e-3), q2, dq2, qd, z)
                for p, c in slow.items()}
        assert np.allclose(got, want["hub"], rtol=1e-10, atol=1e-10), (got, want["hub"])
        assert not np.allclose(got, want["paper"], rtol=1e-6, atol=1e-9)


@KERNEL_PATHS
def test_dead_zone_actuator_warns_once_when_a_torque_flips_every_step(fmu_dir, compiled):
    """docs/hosts.md: when a channel's step-to-step change reverses its sign on 20 consecutive
    steps, each change above 1 N m, the DeadZoneActuator warns once, naming the channel, the time
    and the step. tau_c1 = +-20 N m alternating (tau1 = +-15 N m, changes of 30 N m): the 20th
    reversal comes with the 21st step (the first change has no predecessor), so 20 steps are
    silent and the 21st warns; later steps do not warn again. A streak broken after 19 reversals,
    and changes of 0.9 N m (below the 1 N m that counts), never warn; tau0 and tau2 stay
    constant and are never named."""
    from fmus.dead_zone_fmu import CHATTER_MIN, CHATTER_STEPS
    assert (CHATTER_STEPS, CHATTER_MIN) == (20, 1.0)          # the numbers docs/hosts.md states
    h = 1e-4

    def run(commands):
        """tau_c1 = commands[k] during step k; the warnings, with the step they came at."""
        f = FmuDriver(fmu_dir / "DeadZoneActuator.fmu")
        try:
            f.initialize({"compiled_kernels": compiled})
            warnings = []
            for k, tc in enumerate(commands):
                f.set(["tau_c0", "tau_c1", "tau_c2"], [30.0, tc, -30.0])
                f.get()                                          # what a master reads and sends on
                before = len(f.messages)
                f.slave.doStep(k * h, h)
                warnings += [(k, m) for st, m in f.messages[before:] if st == 1]
            assert not f.errors(), f.errors()
            return warnings
        finally:
            f.free()

    flip = [20.0 if k % 2 == 0 else -20.0 for k in range(40)]
    assert run(flip[:20]) == []
    warned = run(flip)
    assert len(warned) == 1, warned
    k, text = warned[0]
    assert k == 20, warned
    assert text.startswith("instance: tau1 flips every communication step (20 steps in a row, last change 30 N m, "
                           f"t={20 * h:g}): the sampled loop is unstable at step {h:g} s"), text
    broken = flip[:20] + [flip[19]] + flip[19:39]                # a repeat resets the count
    assert run(broken) == []
    small = [5.45 if k % 2 == 0 else 6.35 for k in range(40)]    # tau1 = 0.45 / 1.35 N m: changes 0.9 N m
    assert run(small) == []
