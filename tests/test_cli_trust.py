"""The `spacerobot` command under a careless or hostile user (issue 16, items 2, 4 and the CLI's
part of 6; issue 17, item 3): bad time options, output locations that cannot take the
results, a full disk, Ctrl-C at any time, a decimation that does not divide the step count,
and the one-call-per-FMU recording (bitwise equal to reading the record-only outputs apart).

In-process (`cli.main`) where no signal is involved; Ctrl-C through subprocesses of
`.venv/bin/spacerobot --no-build` on the session's FMUs (tests/conftest.py), started with SIGINT
at its default disposition (a runner that starts the suite in the background leaves it
ignored, and Python then keeps ignoring it)."""
from __future__ import annotations

import errno
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator import cli, runs, scenarios
from orchestrator.master import CoSimulation, Interrupted, deferred_sigint

REPO = Path(__file__).resolve().parent.parent
SPACEROBOT = Path(sys.executable).parent / "spacerobot"
SHORT = "0.05"          # s: 1000 steps of the paper scenario, enough for every code path here


@pytest.fixture(scope="session")
def build_dir(ssp_dir, tmp_path_factory):
    """A --build-dir holding the session's SSPs (run --no-build reads build_dir/ssp)."""
    b = tmp_path_factory.mktemp("cli_trust_build")
    (b / "ssp").symlink_to(ssp_dir, target_is_directory=True)
    return b


def _main(build_dir, *args):
    """cli.main in-process: (exit code or message, captured at the SystemExit) or None."""
    try:
        cli.main(["--build-dir", str(build_dir), *map(str, args)])
    except SystemExit as exc:
        return exc.code
    return None


def _no_run(monkeypatch):
    """Any co-simulation started from here on fails the test: refusals come before the run."""
    def refuse(self):
        raise AssertionError("a co-simulation started")
    monkeypatch.setattr(CoSimulation, "run", refuse)


# ------------------------------------------------------------------ time options (item 6)
@pytest.mark.parametrize("option, value, text", [
    ("--step", "0", "step=0.0: must be a finite number > 0"),
    ("--step", "nan", "step=nan: must be a finite number > 0"),
    ("--step", "-1", "step=-1.0: must be a finite number > 0"),
    ("--step", "inf", "step=inf: must be a finite number > 0"),
    ("--stop-time", "inf", "stop_time=inf: must be a finite number > the start time"),
    ("--stop-time", "nan", "stop_time=nan: must be a finite number > the start time"),
    ("--stop-time", "-1", "stop_time=-1.0: must be a finite number > the start time"),
])
def test_bad_time_option_is_one_line_before_anything(build_dir, tmp_path, capsys, monkeypatch, option, value, text):
    """Before: `--step 0` and `--stop-time inf` ended in a traceback (ZeroDivisionError,
    OverflowError), `--step nan` in `cannot convert float NaN to integer`, and `--step -1`
    first printed a stability warning. Now one line naming the value, nothing else on stderr
    (no stability warning), no run, and the earlier results untouched (nothing started)."""
    _no_run(monkeypatch)
    out = tmp_path / "out"
    out.mkdir()
    (out / "paper_wAFA.csv").write_text("earlier\n")
    for command in ("run", "compare"):
        args = [command] + (["paper_wAFA"] if command == "run" else []) + \
               ["--no-build", "--quiet", "--out", out, option, value]
        code = _main(build_dir, *args)
        assert isinstance(code, str) and code.startswith("error: ") and text in code, code
        assert "\n" not in code
        assert capsys.readouterr().err == ""          # no WARNING (stability) before the refusal
    assert (out / "paper_wAFA.csv").read_text() == "earlier\n"


def test_negative_step_through_the_command_is_one_line(build_dir):
    """The real command (subprocess): `--step=-1` exits 1 with one line on stderr."""
    p = subprocess.run([str(SPACEROBOT), "--build-dir", str(build_dir), "run", "paper_wAFA", "--no-build",
                        "--step=-1", "--stop-time", SHORT], capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and p.stderr.strip() == "error: step=-1.0: must be a finite number > 0 (s)", p.stderr


def test_build_dir_that_is_a_file(tmp_path, monkeypatch):
    """Before: `SSP file <file>/ssp/paper_wAFA.ssp not found`, or with a build a
    NotADirectoryError traceback. Now one line naming the option and the path."""
    _no_run(monkeypatch)
    f = tmp_path / "afile"
    f.write_text("")
    for extra in (["--no-build"], []):
        code = _main(f, "run", "paper_wAFA", "--stop-time", SHORT, "--out", tmp_path / "out", *extra)
        assert code == f"error: --build-dir {f} is a file", code
    code = _main(f / "sub", "run", "paper_wAFA", "--no-build", "--out", tmp_path / "out")
    assert code == f"error: --build-dir {f / 'sub'}: {f} is a file", code


# ------------------------------------------------------------------ output locations (item 4)
def _locations(tmp_path):
    f = tmp_path / "afile"
    f.write_text("")
    csv_dir = tmp_path / "csvdir"
    (csv_dir / "paper_wAFA.csv").mkdir(parents=True)
    return {"a file": (f, f"output folder {f} is a file"),
            "under a file": (f / "sub", f"output folder {f / 'sub'}: {f} is a file"),
            "CSV path a folder": (csv_dir, f"output file {csv_dir / 'paper_wAFA.csv'} exists and is not a file")}


@pytest.mark.parametrize("case", ["a file", "under a file", "CSV path a folder"])
def test_unusable_out_is_refused_before_the_run(build_dir, tmp_path, monkeypatch, case):
    """Before: a traceback after the whole simulation (FileExistsError, NotADirectoryError,
    IsADirectoryError) and every result lost. Now one line naming the path, before any run."""
    _no_run(monkeypatch)
    out, text = _locations(tmp_path)[case]
    code = _main(build_dir, "run", "paper_wAFA", "--no-build", "--quiet", "--stop-time", SHORT, "--out", out)
    assert code == f"error: {text}", code


@pytest.mark.parametrize("command", ["compare", "sweep", "plant"])
def test_out_that_is_a_file_for_the_other_commands(build_dir, tmp_path, monkeypatch, command):
    """Before: compare and sweep ended in a NotADirectoryError traceback. Now one line, before
    any work (`sweep` is refused before its spec is even run)."""
    _no_run(monkeypatch)
    f = tmp_path / "afile"
    f.write_text("")
    args = {"compare": ["compare", "--no-build", "--stop-time", SHORT],
            "sweep": ["sweep", "fidelity", "--quick", "--no-build"],
            "plant": ["plant", "--stop-time", SHORT]}[command]
    code = _main(build_dir, *args, "--out", f)
    assert code == f"error: output folder {f} is a file", code


def test_read_only_out_is_refused_before_the_run(build_dir, tmp_path, monkeypatch):
    """A folder this process cannot create files in. As root, permission bits do not stop
    writes, so the check creates a probe file; the test then uses a folder where even root
    cannot create files (/sys here), and is skipped where there is none."""
    _no_run(monkeypatch)
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        probe = ro / "probe"
        try:
            probe.write_text("")
            probe.unlink()
            writable = True
        except OSError:
            writable = False
        if writable:                      # root: try a file system root cannot write either
            ro = Path("/sys")
            try:
                (ro / "spacerobot-probe").write_text("")
                (ro / "spacerobot-probe").unlink()
                pytest.skip("running as root with no unwritable folder available (permission bits are ignored)")
            except OSError:
                pass
        code = _main(build_dir, "run", "paper_wAFA", "--no-build", "--quiet", "--stop-time", SHORT,
                     "--out", ro / "out")
        assert isinstance(code, str) and code.startswith(f"error: output folder {ro / 'out'}: ") and str(ro) in code, code
    finally:
        (tmp_path / "ro").chmod(0o755)


def test_a_new_run_removes_the_earlier_results_first(build_dir, tmp_path):
    """A run refused before it starts (an unknown parameter) writes nothing, and the earlier
    run's CSV and JSON of the same scenario are gone, so they cannot pass for its result; one
    refused at initialization writes its (empty) results marked failed. Other scenarios' files
    in the folder are left alone."""
    out = tmp_path / "out"
    out.mkdir()
    for setting, text in (("plant.nosuch=1", "plant has no parameter 'nosuch'"), ("plant.l1=-1", "l1=-1.0")):
        for name in ("paper_wAFA.csv", "paper_wAFA.json", "paper_woAFA.csv"):
            (out / name).write_text("earlier\n")
        code = _main(build_dir, "run", "paper_wAFA", "--no-build", "--quiet", "--stop-time", SHORT, "--out", out,
                     "--set", setting)
        assert isinstance(code, str) and code.startswith("error: ") and text in code, code
        if setting == "plant.nosuch=1":
            assert sorted(p.name for p in out.iterdir()) == ["paper_woAFA.csv"]
        else:
            meta = json.loads((out / "paper_wAFA.json").read_text())
            assert meta["status"] == "failed" and "initialization failed" in meta["error"] and meta["rows"] == 0
        assert (out / "paper_woAFA.csv").read_text() == "earlier\n"


def test_results_are_written_whole_and_marked(build_dir, tmp_path):
    """A complete run: CSV and JSON, `"status": "complete"`, the row count, no temporary file."""
    out = tmp_path / "out"
    assert _main(build_dir, "run", "paper_wAFA", "--no-build", "--quiet", "--stop-time", SHORT, "--out", out) is None
    meta = json.loads((out / "paper_wAFA.json").read_text())
    rows = np.loadtxt(out / "paper_wAFA.csv", delimiter=",", skiprows=1, ndmin=2)
    assert meta["status"] == "complete" and meta["error"] is None and meta["rows"] == len(rows) == 51
    assert sorted(p.name for p in out.iterdir()) == ["paper_wAFA.csv", "paper_wAFA.json"]


@pytest.mark.parametrize("failing_write", [1, 2])
def test_disk_full_leaves_no_file_that_looks_complete(build_dir, tmp_path, monkeypatch, failing_write):
    """Disk full (ENOSPC) while writing the CSV (the first file: its data cut short, as a full
    disk does) or the JSON (the second file, at its flush to disk): exit with one line naming
    the file, and neither file of the run nor a temporary one left. Before: a CSV cut
    mid-number that pandas read without complaint, and no JSON."""
    out = tmp_path / "out"
    calls = []
    real_fsync = os.fsync
    real_savetxt = np.savetxt

    def full_savetxt(f, *a, **kw):            # half the data reaches the file, then ENOSPC
        real_savetxt(f, *a, **kw)
        f.seek(f.tell() // 2)
        f.truncate()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def fsync(fd):
        calls.append(fd)
        if len(calls) == failing_write:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_fsync(fd)

    if failing_write == 1:
        monkeypatch.setattr(np, "savetxt", full_savetxt)
    else:
        monkeypatch.setattr(os, "fsync", fsync)
    code = _main(build_dir, "run", "paper_wAFA", "--no-build", "--quiet", "--stop-time", SHORT, "--out", out)
    name = "paper_wAFA.csv" if failing_write == 1 else "paper_wAFA.json"
    assert code == f"error: cannot write {out / name}: No space left on device; nothing written there", code
    assert list(out.iterdir()) == []


def test_write_atomic_keeps_the_earlier_file_on_failure(tmp_path):
    """The unit: a failing writer leaves the earlier file as it was and no temporary file."""
    path = tmp_path / "x.txt"
    path.write_text("earlier")

    def fail(f):
        f.write("part")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    with pytest.raises(runs.OutputError, match="No space left on device"):
        runs.write_atomic(path, fail)
    assert path.read_text() == "earlier" and [p.name for p in tmp_path.iterdir()] == ["x.txt"]
    runs.write_atomic(path, lambda f: f.write("new"))
    assert path.read_text() == "new" and (path.stat().st_mode & 0o777) == (0o666 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# ------------------------------------------------------------------ decimation (item 6)
def test_decimation_not_dividing_still_records_the_final_point(build_dir, tmp_path):
    """Before: 200 steps with --decimation 3 recorded t = 0 .. 0.0099 and dropped t = 0.01.
    Decided: the final point is always recorded (the last interval is then shorter), so a
    run's end state is never lost; the rows are the same otherwise."""
    out = tmp_path / "out"
    assert _main(build_dir, "run", "paper_wAFA", "--no-build", "--quiet", "--stop-time", "0.01",
                 "--decimation", "3", "--out", out) is None
    t = np.loadtxt(out / "paper_wAFA.csv", delimiter=",", skiprows=1, ndmin=2)[:, 0]
    assert len(t) == 200 // 3 + 2
    np.testing.assert_array_equal(t[:-1], np.arange(67) * 3 * 5e-5)      # same arithmetic: start + k h
    assert t[-1] == 0.01


# ------------------------------------------------------------------ recording (issue 17, item 3)
def test_one_get_real_per_fmu_and_step(ssp_dir, monkeypatch):
    """Each FMU is read by one fmi2GetReal per step: its exchanged prefix at non-recording
    steps, the exchanged and record-only outputs together at recording steps (one contiguous
    value-reference list)."""
    import orchestrator.fmu as fmu_module
    calls = []
    real = fmu_module.Fmu.instantiate

    def instantiate(self):          # each instance's raw fmi2GetReal counted
        real(self)
        get = self.raw_get_real

        def counting(c, vr, n, values):
            calls.append(self.name)
            return get(c, vr, n, values)
        self.raw_get_real = counting
        return self
    monkeypatch.setattr(fmu_module.Fmu, "instantiate", instantiate)
    sim = CoSimulation(scenarios.load("paper_wAFA", ssp_dir), 5e-5, 1e-3, decimation=4, quiet=True)
    r = sim.run()
    n_fmus = len(sim.order)
    assert len(calls) == (sim.n_steps + 1) * n_fmus          # one per FMU and communication point
    assert len(r.time) == 6 and len(r.names) > 3


def test_recording_everything_changes_no_value(ssp_dir):
    """The values recorded with every output are bitwise those of a minimal recording for the
    shared columns (reading the record-only outputs in the same call changes nothing)."""
    spec = scenarios.load("practical_wAFA", ssp_dir)
    full = CoSimulation(spec, 1e-3, 0.05, quiet=True).run()
    few = CoSimulation(spec, 1e-3, 0.05, record=["plant.q0", "plant.q2", "actuator.tau1"], decimation=1,
                       quiet=True).run()
    for name in few.names:
        assert full[name].tobytes() == few[name].tobytes(), name


# ------------------------------------------------------------------ Ctrl-C (item 2)
@pytest.fixture
def sigint_default():
    """SIGINT at Python's default handler for the test, as in a terminal: a test process started
    in the background by a shell without job control (CI, a script's `&`) inherits SIGINT
    ignored, and Python then leaves it ignored."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def test_deferred_sigint_sets_a_flag_and_hands_on_an_unconsumed_request(sigint_default):
    """Inside: SIGINT only sets the flag (no KeyboardInterrupt); outside again: the previous
    handler is back, and a request no run consumed is handed to it."""
    previous = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt):
        with deferred_sigint() as flag:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)                # the handler runs here; nothing is raised
            assert flag.requested
            reached = True
    assert reached and signal.getsignal(signal.SIGINT) is previous


def test_ctrl_c_in_process_stops_at_a_communication_point(ssp_dir, sigint_default):
    """A SIGINT from another thread 0.3 s into a 5 s paper run: Interrupted with the rows up to
    there and the time reached, SIGINT's handler restored, and the host process runs the next
    co-simulation normally (every FMU was terminated and freed)."""
    spec = scenarios.load("paper_wAFA", ssp_dir)
    sim = CoSimulation(spec, 5e-5, 5.0, decimation=20, quiet=True)
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(Interrupted) as info:
            sim.run()
    finally:
        timer.cancel()
    exc = info.value
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    if exc.time is None:                     # (a very slow load: interrupted before t0)
        assert "before t=0" in str(exc)
    else:
        assert 0 <= exc.time < 5.0 and f"at t={exc.time:.9g} s of 5 s" in str(exc)
        assert len(exc.results.time) == int(exc.time / 1e-3 + 1e-9) + 1 and exc.results.time[-1] <= exc.time
    again = CoSimulation(spec, 5e-5, 2e-3, decimation=20, quiet=True).run()
    assert len(again.time) == 3 and np.all(np.isfinite(again.values))


def _spawn(build_dir, out, stop_time, command=("run", "paper_wAFA")):
    return subprocess.Popen([str(SPACEROBOT), "--build-dir", str(build_dir), *command, "--no-build",
                             "--stop-time", str(stop_time), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _interrupt(build_dir, out, stop_time, delay=None, after_line=None):
    """One `spacerobot run` interrupted `delay` s after its start, or right after it printed a
    stderr line containing `after_line`; (return code, stderr, JSON or None). An earlier run's
    files are put in place first: they must not survive looking current."""
    out.mkdir(parents=True, exist_ok=True)
    for f in out.iterdir():
        f.unlink()
    (out / "paper_wAFA.csv").write_text("earlier\n")
    (out / "paper_wAFA.json").write_text(json.dumps({"status": "complete", "error": None}))
    p = _spawn(build_dir, out, stop_time)
    err = ""
    if after_line is not None:
        for line in p.stderr:
            err += line
            if after_line in line:
                break
    else:
        time.sleep(delay)
    p.send_signal(signal.SIGINT)
    o, e = p.communicate(timeout=300)
    err += e
    js = out / "paper_wAFA.json"
    meta = json.loads(js.read_text()) if js.exists() else None
    return p.returncode, err, meta


def _check_interrupted(rc, err, meta, out):
    """What every interrupted `spacerobot run` must show: no crash, no traceback, 130 (or 0 if
    it had finished), its last stderr line `error: interrupted ...`, and the earlier run's files
    gone unless this run wrote its own, marked; or, interrupted while the command was still
    starting (before it read its command line), the folder untouched and the line saying so."""
    assert rc in (0, 130), (rc, err[-2000:])
    assert "Traceback" not in err, err[-3000:]
    last = err.strip().splitlines()[-1] if err.strip() else ""
    if rc == 130:
        assert last.startswith("error: interrupted (Ctrl-C)"), err[-500:]
    if last.endswith("while starting: no output folder touched"):
        assert (out / "paper_wAFA.csv").read_text() == "earlier\n" and meta == {"status": "complete", "error": None}
        return "starting"
    if meta is None:
        assert not (out / "paper_wAFA.csv").exists()           # no CSV without its JSON
    else:
        assert (out / "paper_wAFA.csv").read_text() != "earlier\n"
        if rc == 130 and meta["status"] == "complete":     # the Ctrl-C came just after the run wrote them
            assert meta["error"] is None and last.endswith("; finished and complete: paper_wAFA"), last
        elif rc == 130:
            assert meta["status"] == "interrupted" and meta["error"].startswith("interrupted (Ctrl-C)")
        else:
            assert meta["status"] == "complete" and meta["error"] is None
    return "written" if meta is not None else "removed"


def test_ctrl_c_in_the_loop_exits_130_with_marked_results(build_dir, tmp_path):
    """SIGINT right after the run reported 10 %: exit 130, the rows up to there written, the
    JSON's error saying interrupted and the time reached. Before: a KeyboardInterrupt
    traceback with nothing written, or `fast_controller: fmi2SetReal returned Fatal`, some
    followed by SIGSEGV."""
    out = tmp_path / "out"
    rc, err, meta = _interrupt(build_dir, out, 0.2, after_line=" 10%")
    _check_interrupted(rc, err, meta, out)
    assert rc == 130 and meta is not None, err[-2000:]
    t = np.loadtxt(out / "paper_wAFA.csv", delimiter=",", skiprows=1, ndmin=2)[:, 0]
    reached = float(meta["error"].split("at t=")[1].split(" s of 0.2 s")[0])     # the time reached
    assert meta["rows"] == len(t) and 0.02 <= reached < 0.2 and reached - 1e-3 < t[-1] <= reached


def test_ctrl_c_in_compare_exits_130_without_a_report(build_dir, tmp_path):
    """compare: Ctrl-C in DSC-wAFA's loop stops the comparison there: that run's files marked
    interrupted, no DSC-woAFA run, no report (the earlier one removed at the start)."""
    out = tmp_path / "out"
    (out / "paper").mkdir(parents=True)
    for name in ("report.md", "metrics.json", "paper_woAFA.csv", "paper_woAFA.json"):
        (out / "paper" / name).write_text("earlier\n")
    p = _spawn(build_dir, out, 0.2, command=("compare",))
    err = ""
    for line in p.stderr:
        err += line
        if " 10%" in line:
            break
    p.send_signal(signal.SIGINT)
    err += p.communicate(timeout=300)[1]
    assert p.returncode == 130 and "Traceback" not in err, err[-2000:]
    assert err.strip().splitlines()[-1].startswith("error: interrupted (Ctrl-C) at t="), err[-500:]
    assert sorted(f.name for f in (out / "paper").iterdir()) == ["paper_wAFA.csv", "paper_wAFA.json"]
    meta = json.loads((out / "paper" / "paper_wAFA.json").read_text())
    assert meta["status"] == "interrupted" and meta["error"].startswith("interrupted (Ctrl-C) at t=")


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.3, 1.5, 3.0])
def test_ctrl_c_at_a_few_times(build_dir, tmp_path, delay):
    """Start-up, loading/initialization and the loop, roughly (the machine's load moves them)."""
    out = tmp_path / "out"
    rc, err, meta = _interrupt(build_dir, out, 0.2, delay=delay)
    _check_interrupted(rc, err, meta, out)


@pytest.mark.slow
def test_twenty_interrupts_at_random_times(build_dir, tmp_path):
    """Issue 16's measure: 20 Ctrl-C at random times into `spacerobot run paper_wAFA
    --stop-time 5` (10-25 s each on this shared machine; the times uniform over [0.15 s, 12 s]:
    start-up, loading, initialization and the loop): zero crashes, every exit 130 or 0, the
    JSON's error set whenever a JSON was written with 130. (The first ~0.1 s is the
    interpreter's own start-up, before any of our code runs: Python then prints
    KeyboardInterrupt and exits 1, with nothing touched.) About 3 minutes."""
    rng = random.Random(16)
    table = []
    for i in range(20):
        delay = rng.uniform(0.15, 12.0)
        out = tmp_path / f"out{i}"
        rc, err, meta = _interrupt(build_dir, out, 5.0, delay=delay)
        last = err.strip().splitlines()[-1] if err.strip() else ""
        table.append((delay, rc, _check_interrupted(rc, err, meta, out), None if meta is None else meta["error"], last))
    print("\ndelay s | exit | files | JSON error | last stderr line")
    for delay, rc, files, error, last in table:
        print(f"{delay:7.2f} | {rc:4d} | {files} | {error} | {last}")


def test_ctrl_c_just_after_a_run_wrote_its_results_says_they_are_complete(tmp_path, monkeypatch, capsys):
    """The window a random Ctrl-C can hit (seen once in 20 in CI): after run_scenario wrote the
    CSV and a JSON saying complete, before the command returned. Exit 130, and the line says the
    results are whole instead of only that earlier ones were removed."""
    from orchestrator import cli
    (tmp_path / "paper_wAFA.json").write_text(json.dumps({"status": "complete", "error": None}))
    (tmp_path / "paper_woAFA.json").write_text(json.dumps({"status": "interrupted", "error": "interrupted"}))
    (tmp_path / "metrics.json").write_text("[1, 2]")          # not a run's: no status, ignored
    monkeypatch.setattr(cli, "_PREPARED", [tmp_path])
    exc = cli._interrupted(KeyboardInterrupt())
    assert exc.code == 130
    assert capsys.readouterr().err.strip().endswith("were removed first; finished and complete: paper_wAFA")
