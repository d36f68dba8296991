"""Every script in examples/ runs, on a short horizon, so that none can rot (docs/scripting.md).

Each runs as a user runs it: a subprocess with a fresh temporary folder as its working
directory, on the FMUs and SSPs the session built (a build folder made of links to them,
`--build-dir ... --no-build`: nothing is rebuilt). A test checks the exit status and the lines
the example promises; the numbers themselves are tested in tests/test_api.py.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
EXAMPLES = REPO / "examples"


@pytest.fixture(scope="session")
def build_dir(fmu_dir, ssp_dir, tmp_path_factory):
    """A build folder (fmus/, ssp/) that is the session's FMUs and SSPs."""
    out = tmp_path_factory.mktemp("examples_build")
    (out / "fmus").symlink_to(fmu_dir, target_is_directory=True)
    (out / "ssp").symlink_to(ssp_dir, target_is_directory=True)
    return out


def run_example(name, build_dir, tmp_path, *args, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               MPLBACKEND="Agg")
    res = subprocess.run([sys.executable, str(EXAMPLES / name), "--build-dir", str(build_dir), "--no-build", *args],
                         cwd=tmp_path, capture_output=True, text=True, timeout=timeout, env=env)
    assert res.returncode == 0, f"{name} failed (rc {res.returncode}):\n{res.stdout[-2000:]}\n{res.stderr[-3000:]}"
    return res.stdout


def test_every_example_is_tested():
    tested = {"paper_comparison.py", "gain_study.py", "step_and_change.py", "swap_fmu.py", "export_ssp.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


@pytest.mark.slow
def test_paper_comparison(build_dir, tmp_path):
    out = run_example("paper_comparison.py", build_dir, tmp_path, "--stop-time", "0.2")
    assert "DSC-wAFA: max |e| over [0.0, 0.2] s" in out and "DSC-woAFA" in out
    assert (tmp_path / "paper_comparison.png").stat().st_size > 10_000


@pytest.mark.slow
def test_gain_study(build_dir, tmp_path):
    out = run_example("gain_study.py", build_dir, tmp_path, "--stop-time", "0.3", "--gains", "5", "20")
    lines = (tmp_path / "gain_study.csv").read_text().splitlines()
    assert lines[0] == "c1,e_max1,e_rms1,tau_rms1" and len(lines) == 3, out
    e5, e20 = (float(line.split(",")[1]) for line in lines[1:])
    assert e5 != e20        # the gain reached the controller


def test_step_and_change(build_dir, tmp_path):
    out = run_example("step_and_change.py", build_dir, tmp_path, "--stop-time", "0.4")
    assert "refused: cannot set reference.q_desired1 at t=0.2 s: it is a fixed parameter" in out
    moved = float(out.split("after the set-point moved")[0].rsplit("q1 = ", 1)[1].split()[0])
    kept = float(out.split("without the change")[0].rsplit("q1 = ", 1)[1].split()[0])
    assert moved != kept, out


@pytest.mark.slow
def test_swap_fmu(build_dir, tmp_path):
    from plant import native
    if native.find_compiler() is None:
        pytest.skip("no C compiler found (set CC, or install cc/gcc/clang)")
    out = run_example("swap_fmu.py", build_dir, tmp_path, "--stop-time", "0.3")
    # the native C actuator computes Eq. 21 as the numpy one does: round-off at most (measured 0)
    for name in ("actuator.tau1", "plant.q1"):
        diff, span = out.split(f"{name}: max |yours - ours| = ")[1].split("\n")[0].split(" (range ")
        assert float(diff) <= 1e-9 * float(span.rstrip(")")), out


@pytest.mark.slow
def test_export_ssp(build_dir, tmp_path):
    pytest.importorskip("libcosimpy", reason="libcosimpy not installed (pip install -e '.[external]')")
    out = run_example("export_ssp.py", build_dir, tmp_path, "--stop-time", "0.2")
    assert (tmp_path / "practical_wAFA_wide_deadzone.ssp").is_file()
    assert "libcosim: q1(0.2 s)" in out, out
