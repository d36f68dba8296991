"""The component validation kit (orchestrator/validation/): every FMU carries its reference
results under extra/validation/ and passes them, on the compiled and the numpy path; a changed
parameter fails naming the outputs; a repacked FMU still passes; bad input is one error line;
the hosts docs/validation.md describes (fmpy.simulate_fmu, libcosim, Ecos) reproduce the files
it tells them to compare with.

The tolerances are the kit's own (validation.tolerance_for, with their reasons); the tests check
that the FMUs meet them, and that what the docs promise about other hosts holds within them."""
import importlib.util
import json
import shutil
import struct
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from orchestrator import validation
from orchestrator.results import Results
from orchestrator.cli import main
from plant import table1

MODELS = validation.MODELS
# Every FMU on each path it carries: the compiled kernels (default) and the numpy reference path.
PATHS = [(m, sets) for m in MODELS for sets in ([], ["compiled_kernels=false"])
         if not (m == "Reference" and sets)]


@pytest.fixture(scope="module")
def kit(fmu_dir, tmp_path_factory):
    """Copies of the session's FMUs (built without references) with their references attached,
    as `spacerobot build` does: (folder, {model: Reference})."""
    out = tmp_path_factory.mktemp("validation_fmus")
    for m in MODELS:
        shutil.copy2(fmu_dir / f"{m}.fmu", out)
    return out, validation.attach_references(out, quiet=True)


@pytest.fixture(scope="module")
def reference_files(kit, tmp_path_factory):
    """Every FMU's extra/validation/ files in one folder (as a user would unzip them)."""
    folder, _ = kit
    out = tmp_path_factory.mktemp("validation_references")
    for m in MODELS:
        with zipfile.ZipFile(folder / f"{m}.fmu") as zf:
            for name in zf.namelist():
                if name.startswith(validation.FOLDER + "/"):
                    (out / name.rsplit("/", 1)[1]).write_bytes(zf.read(name))
    return out


def run_cli(argv, capsys):
    """(exit code, stdout) of `spacerobot <argv>`."""
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().out


def _entry_bytes(data: bytes, info: zipfile.ZipInfo) -> bytes:
    """An entry's local header and compressed data as stored in the archive."""
    name_len, extra_len = struct.unpack("<HH", data[info.header_offset + 26:info.header_offset + 30])
    return data[info.header_offset:info.header_offset + 30 + name_len + extra_len + info.compress_size]


# ------------------------------------------------------------------------------ the files
@pytest.mark.parametrize("model", MODELS)
def test_references_are_appended_leaving_every_entry_as_built(fmu_dir, kit, model):
    """The entries the FMU had keep their bytes and order; the new ones are extra/validation/
    files only; the FMU still reads and validates with fmpy."""
    folder, _ = kit
    before, after = (fmu_dir / f"{model}.fmu").read_bytes(), (folder / f"{model}.fmu").read_bytes()
    with zipfile.ZipFile(fmu_dir / f"{model}.fmu") as a, zipfile.ZipFile(folder / f"{model}.fmu") as b:
        old, new = a.infolist(), b.infolist()
        assert [i.filename for i in new[:len(old)]] == [i.filename for i in old]
        for i, j in zip(old, new):
            assert _entry_bytes(before, i) == _entry_bytes(after, j), i.filename
        added = [i.filename for i in new[len(old):]]
    feedthrough = model not in ("SpaceRobotPlant", "Reference")
    expected = [f"{model}_in.csv", f"{model}_ref.csv"] + ([f"{model}_ref_after_step.csv"] if feedthrough else []) \
        + [f"{model}_interface.json", f"{model}_reference.json", "README.md"]
    assert added == [f"{validation.FOLDER}/{n}" for n in expected]
    assert validate_fmu(str(folder / f"{model}.fmu")) == []
    assert read_model_description(str(folder / f"{model}.fmu")).guid == \
        read_model_description(str(fmu_dir / f"{model}.fmu")).guid


@pytest.mark.parametrize("model", MODELS)
def test_files_time_first_full_precision(kit, model):
    """CSV: `time` first, on the 1 ms grid t_k = k h exactly; every value reads back as the
    double it was (repr); the JSON says how the files were made."""
    folder, refs = kit
    ref = refs[model]
    with zipfile.ZipFile(folder / f"{model}.fmu") as zf:
        for kind, table in (("in", ref.inputs), ("ref", ref.expected)):
            text = zf.read(f"{validation.FOLDER}/{model}_{kind}.csv").decode()
            assert text.splitlines()[0].split(",")[0] == "time"
            back = Results.parse_csv(text, kind)
            assert back.names == table.names
            assert np.array_equal(back.values, table.values) and np.array_equal(back.time, table.time)
            assert np.array_equal(back.time, np.arange(len(back.time)) * validation.STEP)
        made = json.loads(zf.read(f"{validation.FOLDER}/{model}_reference.json"))
        readme = zf.read(f"{validation.FOLDER}/README.md").decode()
    # provenance by content (the build inputs' digest), never the git commit: FMU bytes depend on content alone
    assert made["step"] == validation.STEP and made["code"]["fmus"][model] == made["guid"] and "git" not in made["code"]
    assert made["tolerance"]["reason"] and made["inputs"]
    if model != "Reference":
        assert made["parameters"]["compiled_kernels"] is False      # the numpy reference path
    assert f"{model}_ref.csv" in readme
    assert ("compiled_kernels" in readme) == (model != "Reference")


# docs/validation.md's table, in seconds, written out here (not PLANT_PULSES, which made them)
DOCUMENTED_PULSES = [("tau1", 0.02, 0.10, 2.0), ("tau2", 0.04, 0.08, -1.0), ("tau0", 0.12, 0.16, 0.5),
                     ("tau1", 0.18, 0.22, -2.0), ("tau2", 0.22, 0.28, 1.5)]


def test_plant_inputs_are_the_documented_pulses(kit):
    _, refs = kit
    inputs = refs["SpaceRobotPlant"].inputs
    assert inputs.names == ["tau0", "tau1", "tau2"] and len(inputs.time) == 301
    t = inputs.time
    want = np.zeros((len(t), 3))
    for name, start, end, amplitude in DOCUMENTED_PULSES:
        want[(t >= start - 1e-9) & (t < end - 1e-9), inputs.names.index(name)] += amplitude
    assert np.array_equal(inputs.values, want)


def test_actuator_sees_every_region_and_both_boundaries(kit):
    """The actuator's input puts each joint's command (tau_c + tau_f, the default arrangement) in
    the left region, exactly on b_l, in the band, exactly on b_r and in the right region, in the
    closed-loop part itself (not only in the designed sweep) for the three open regions."""
    _, refs = kit
    inputs = refs["DeadZoneActuator"].inputs
    md_start = {v["name"]: v["start"] for v in refs["DeadZoneActuator"].interface["variables"]}
    loop_rows = validation.CLOSED_LOOP_STEPS + 1
    for j in (1, 2):
        b_l, b_r = md_start[f"b_l{j}"], md_start[f"b_r{j}"]
        tc, tf = inputs[f"tau_c{j}"], inputs[f"tau_f{j}"]
        counts = validation.regions(tc, tf, b_l, b_r)
        assert all(n > 0 for n in counts.values()), (j, counts)
        loop = validation.regions(tc[:loop_rows], tf[:loop_rows], b_l, b_r)
        assert loop["left"] > 0 and loop["band"] > 0 and loop["right"] > 0, (j, loop)


def test_slow_controller_sees_its_transient(kit):
    """Its input history starts at Table 1's q(0) against q_d and the error shrinks; its
    command starts far outside the dead band (tens of N m) and comes back into it."""
    _, refs = kit
    ref = refs["SlowController"]
    q = np.column_stack([ref.inputs[f"q{i}"] for i in range(3)])
    qd = np.column_stack([ref.inputs[f"qd{i}"] for i in range(3)])
    assert np.array_equal(q[0], table1.Q_INITIAL) and np.array_equal(qd[0], table1.Q_DESIRED)
    err = np.abs(q - qd).max(axis=1)
    assert err[-50:].max() < 0.3 * err[0]
    tau = np.abs(ref.expected.values)
    assert tau[0].max() > 30.0 and tau[-50:].min() < 5.0


# ------------------------------------------------------------------------------ validate
@pytest.mark.parametrize("model,sets", PATHS, ids=[f"{m}-{'numpy' if s else 'compiled'}" for m, s in PATHS])
def test_every_fmu_passes_its_reference(kit, model, sets):
    folder, _ = kit
    report = validation.validate(folder / f"{model}.fmu", sets, out=None)
    assert report.passed, "\n".join(report.lines)
    assert report.lines[-1].startswith(f"PASS: {model}")


@pytest.mark.parametrize("model,setting,outputs", [
    ("SpaceRobotPlant", "l1=4", ["q1", "q2", "xi1_1", "xi2_1", "chi", "energy", "q0", "xi1_2", "xi2_2",
                                 "dq0", "dq1", "dq2", "dxi1_1", "dxi1_2", "dxi2_1", "dxi2_2", "dchi",
                                 "angular_momentum"]),          # all 18 outputs (docs/validation.md)
    ("SlowController", "c1=12", ["tau_c0", "tau_c1", "tau_c2"]),
])
def test_changed_parameter_fails_naming_the_outputs(kit, capsys, model, setting, outputs):
    folder, _ = kit
    code, out = run_cli(["validate", str(folder / f"{model}.fmu"), "--set", setting], capsys)
    assert code == 1
    lines = out.splitlines()
    for name in outputs:
        assert any(line.split()[:1] == [name] and "FAIL" in line for line in lines), (name, out)
    assert lines[-1].startswith(f"FAIL: {model}: outputs out of tolerance: ") and outputs[0] in lines[-1]
    assert "expected to fail" in out


def test_repacked_fmu_still_passes(kit, tmp_path, capsys):
    """Unzipped and zipped again with the zip tool (other compression, directory entries, other
    order): the same FMU to a host, and to validate."""
    if not (shutil.which("zip") and shutil.which("unzip")):
        pytest.skip("needs the zip and unzip tools")
    folder, _ = kit
    model = "SlowController"
    src = tmp_path / model
    subprocess.run(["unzip", "-q", str(folder / f"{model}.fmu"), "-d", str(src)], check=True)
    repacked = tmp_path / f"{model}.fmu"
    subprocess.run(["zip", "-q", "-r", "-9", str(repacked), "."], cwd=src, check=True)
    assert repacked.read_bytes() != (folder / f"{model}.fmu").read_bytes()
    code, out = run_cli(["validate", str(repacked)], capsys)
    assert code == 0, out
    assert out.splitlines()[-1].startswith(f"PASS: {model}")


def test_changed_model_description_fails(kit, tmp_path, capsys):
    """A tool that rewrote the model description (here: q0's unit rad -> m) is caught by the
    interface comparison, naming the variable and both values."""
    folder, _ = kit
    original = folder / "SpaceRobotPlant.fmu"
    changed = tmp_path / "SpaceRobotPlant.fmu"
    with zipfile.ZipFile(original) as src, zipfile.ZipFile(changed, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                text = data.decode()
                at = text.index('name="q0"')
                unit = text.index('unit="rad"', at)
                data = (text[:unit] + 'unit="m"' + text[unit + len('unit="rad"'):]).encode()
            dst.writestr(info, data)
    code, out = run_cli(["validate", str(changed)], capsys)
    assert code == 1
    assert "variable q0: unit shipped 'rad', this FMU 'm'" in out
    assert "the model description differs from the shipped one" in out.splitlines()[-1]


def test_interface_comparison_names_each_difference(kit):
    """Every field of every variable is compared, except the start of `compiled_kernels`, which
    records whether the build had a C compiler (BUILD_DEPENDENT_STARTS)."""
    _, refs = kit
    shipped = refs["SlowController"].interface
    assert validation.compare_interface(shipped, shipped) == []
    changed = json.loads(json.dumps(shipped))
    by_name = {v["name"]: v for v in changed["variables"]}
    by_name["compiled_kernels"]["start"] = not by_name["compiled_kernels"]["start"]
    assert validation.compare_interface(shipped, changed) == []
    by_name["c1"]["start"] = 12.0
    by_name["tau_c0"]["causality"] = "local"
    changed["variables"] = [v for v in changed["variables"] if v["name"] != "dqd2"]
    changed["outputDependencies"]["tau_c1"] = ["q0"]
    assert validation.compare_interface(shipped, changed) == [
        "variable c1: start shipped 10.0, this FMU 12.0",
        "variable dqd2: missing (shipped as input)",
        "variable tau_c0: causality shipped 'output', this FMU 'local'",
        f"output tau_c1: dependencies shipped {shipped['outputDependencies']['tau_c1']}, this FMU ['q0']"]


def test_an_fmu_with_references_is_not_attached_twice(kit):
    folder, refs = kit
    with pytest.raises(ValueError, match="already carries reference results"):
        validation.attach(folder / "Reference.fmu", refs["Reference"].files())


def test_reference_dir_for_an_fmu_without_references(fmu_dir, reference_files, capsys):
    """The FMU as built by fmus.build (no extra/validation/): refused with a line that says what
    to pass; with --reference DIR it passes."""
    path = str(fmu_dir / "DeadZoneActuator.fmu")
    code, out = run_cli(["validate", path], capsys)
    assert isinstance(code, str) and code.startswith("error: ") and "carries no reference results" in code
    assert "--reference DIR" in code
    code, out = run_cli(["validate", path, "--reference", str(reference_files)], capsys)
    assert code == 0, out
    assert f"reference: {reference_files}" in out


@pytest.mark.parametrize("argv,message", [
    (["{dir}/README.txt"], "not an FMU (not a zip archive)"),
    (["{dir}/missing.fmu"], "no such FMU file"),
    (["{fmu}", "--set", "l9=3"], "SpaceRobotPlant has no parameter 'l9'"),
    (["{fmu}", "--set", "q0=3"], "q0 is an output of SpaceRobotPlant, not a parameter"),
    (["{fmu}", "--set", "l1=abc"], "SpaceRobotPlant.l1 is a Real: 'abc' is not a number"),
    (["{fmu}", "--set", "compiled_kernels=2"], "SpaceRobotPlant.compiled_kernels is a Boolean: 2 is not true, false, 1 or 0"),
    (["{fmu}", "--set", "l1"], "expected name=value"),
    (["{fmu}", "--step", "3e-4"], "must divide the reference's step 0.001"),
    (["{fmu}", "--step", "0"], "--step 0.0: must be > 0"),
    (["{fmu}", "--reference", "{dir}/nowhere"], "no such directory"),
    (["{fmu}", "--reference", "{dir}"], "no SpaceRobotPlant_in.csv"),
])
def test_bad_input_is_one_error_line(kit, tmp_path, capsys, argv, message):
    folder, _ = kit
    (tmp_path / "README.txt").write_text("not an FMU")
    argv = [a.format(dir=tmp_path, fmu=folder / "SpaceRobotPlant.fmu") for a in argv]
    code, _ = run_cli(["validate"] + argv, capsys)
    assert isinstance(code, str) and code.startswith("error: ") and "\n" not in code, code
    assert message in code, code


def test_refused_parameter_fails_with_the_fmu_message(kit, capsys):
    folder, _ = kit
    code, out = run_cli(["validate", str(folder / "SpaceRobotPlant.fmu"), "--set", "l1=-1"], capsys)
    assert code == 1
    assert "the FMU failed in initialization: SpaceRobotPlant: initialization rejected: l1=-1.0: must be > 0" in out


@pytest.mark.parametrize("model,tolerance", [("SpaceRobotPlant", validation.PLANT_OTHER_STEP),
                                             ("SlowController", validation.ROUND_OFF),
                                             ("DeadZoneActuator", validation.ROUND_OFF)])
def test_other_step_with_held_inputs(kit, model, tolerance):
    """--step 0.25 ms: four steps per reference step with the inputs held. The plant's outputs
    then differ by its integration error (its RK4 substep changes: 1 ms / 18 -> 0.25 ms / 5):
    beyond round-off, within a third of the tolerance validate applies there; the
    SlowController's exact held-input update and the static actuator stay within round-off."""
    folder, refs = kit
    report = validation.validate(folder / f"{model}.fmu", step=2.5e-4, out=None)
    assert report.passed, "\n".join(report.lines)
    assert any(f"({tolerance.tag})" in line for line in report.lines)
    assert "4 steps per reference step" in "\n".join(report.lines)
    if model == "SpaceRobotPlant":
        expected = refs[model].expected
        rel = max(c.worst / np.max(np.abs(expected[c.name])) for c in report.checks)
        assert validation.ROUND_OFF.relative < rel < tolerance.relative / 3


# ------------------------------------------------------------------------------ other hosts
def _compare(result_columns, expected: Results, tol) -> float:
    """Largest deviation over all outputs in units of each output's tolerance."""
    return max(np.max(np.abs(np.asarray(result_columns[n]) - expected[n])) / tol.bound(expected[n])
               for n in expected.names)


def _host_expectation(ref):
    """What docs/validation.md tells a host that reads outputs after doStep to compare with."""
    return ref.after_step if ref.after_step is not None else ref.expected


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_simulate_fmu_matches_the_after_step_file(kit, reference_files, model):
    """fmpy.simulate_fmu fed with <Model>_in.csv (docs/validation.md) gives <Model>_ref.csv for
    the plant and the Reference, <Model>_ref_after_step.csv for the feedthrough FMUs."""
    import fmpy
    from fmpy.util import read_csv
    folder, refs = kit
    ref = refs[model]
    signals = read_csv(reference_files / f"{model}_in.csv")
    kwargs = {"input": signals} if len(signals.dtype.names) > 1 else {}
    result = fmpy.simulate_fmu(str(folder / f"{model}.fmu"), stop_time=float(ref.inputs.time[-1]),
                               output_interval=validation.STEP, output=ref.expected.names, **kwargs)
    assert np.array_equal(result["time"], ref.inputs.time)
    assert _compare(result, _host_expectation(ref), validation.ROUND_OFF) <= 1.0


# The three kinds of output a host sees: states (the plant), direct feedthrough with internal
# state (the SlowController) and static (the actuator); fmpy.simulate_fmu is tested on all five.
HOST_MODELS = ("SpaceRobotPlant", "SlowController", "DeadZoneActuator")
# Feeds each FMU its reference inputs in libcosim (one slave, an override manipulator set before
# each step, the last-value observer after it) or Ecos (set_real before each step, get_real after),
# as docs/validation.md describes; prints {model: {output: [values after steps 1..n]}} as JSON.
_HOST_RUN = textwrap.dedent(r"""
    import json, sys
    sys.path.insert(0, sys.argv[3])
    from orchestrator.validation import Reference, FOLDER
    host, folder, models = sys.argv[1], sys.argv[2], sys.argv[4].split(",")
    out = {}
    for model in models:
        path = f"{folder}/{model}.fmu"
        import zipfile
        with zipfile.ZipFile(path) as zf:
            texts = {n.rsplit("/", 1)[1]: zf.read(n).decode() for n in zf.namelist() if n.startswith(FOLDER + "/")}
        ref = Reference.load(model, texts.get, path)
        rows, outputs = ref.inputs.values.tolist(), ref.expected.names
        got = []
        if host == "libcosim":
            from libcosimpy.CosimExecution import CosimExecution
            from libcosimpy.CosimSlave import CosimLocalSlave
            from libcosimpy.CosimManipulator import CosimManipulator
            from libcosimpy.CosimObserver import CosimObserver
            from libcosimpy.CosimLogging import log_output_level, CosimLogLevel
            log_output_level(CosimLogLevel.ERROR)
            ex = CosimExecution.from_step_size(step_size=int(round(ref.step * 1e9)))
            slave = ex.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name=model))
            manipulator = CosimManipulator.create_override()
            ex.add_manipulator(manipulator)
            observer = CosimObserver.create_last_value()
            ex.add_observer(observer)
            vr = {v.name.decode(): v.reference for v in ex.slave_variables(slave)}
            in_vr, out_vr = [vr[n] for n in ref.inputs.names], [vr[n] for n in outputs]
            for r, v in zip(in_vr, rows[0]):
                ex.real_initial_value(slave, r, v)
            for row in rows[:-1]:
                if in_vr:
                    manipulator.slave_real_values(slave, in_vr, row)
                assert ex.step(1)
                got.append(observer.last_real_values(slave, out_vr))
            del observer, manipulator, ex
        else:
            from orchestrator.hosts import import_ecospy
            import_ecospy()
            from ecospy.EcosSimulation import EcosSimulation
            from ecospy.EcosSimulationStructure import EcosSimulationStructure
            structure = EcosSimulationStructure()
            structure.add_model(model, path)
            sim = EcosSimulation(structure=structure, step_size=ref.step)
            for name, v in zip(ref.inputs.names, rows[0]):
                sim.set_real(f"{model}::{name}", v)
            sim.init()
            for row in rows[:-1]:
                for name, v in zip(ref.inputs.names, row):
                    sim.set_real(f"{model}::{name}", v)
                sim.step(1)
                got.append([sim.get_real(f"{model}::{n}") for n in outputs])
            sim.terminate()
        out[model] = {n: [g[i] for g in got] for i, n in enumerate(outputs)}
    print(json.dumps(out))
""")


@pytest.mark.parametrize("host,module", [("libcosim", "libcosimpy"), ("ecos", "ecospy")])
def test_other_hosts_reproduce_the_documented_files(kit, host, module):
    """libcosim and Ecos, fed as docs/validation.md says, record after each step (rows t_1..t_n)
    what the docs tell their users to compare with, within the kit's tolerance (libcosim passes
    h from integer nanoseconds, one ulp off 1 ms at some steps; Ecos sums the time steps)."""
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} not installed (pip install -e '.[external]')")
    folder, refs = kit
    from orchestrator.provenance import REPO
    res = subprocess.run([sys.executable, "-c", _HOST_RUN, host, str(folder), str(REPO), ",".join(HOST_MODELS)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    for model in HOST_MODELS:
        want = _host_expectation(refs[model])
        rows = Results(want.names, want.time[1:], want.values[1:])
        assert _compare(got[model], rows, validation.ROUND_OFF) <= 1.0, model
