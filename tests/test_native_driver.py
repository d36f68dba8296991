"""tests/c_native/driver.c: every piece of fmus/native called from C on fixed data, each work
array malloc'ed at exactly its *_work_size, run on its own (exit 0: every call returned 0) and
under valgrind's memcheck (no invalid access, no uninitialized read, no leak: exit 0 with
--error-exitcode=1 --leak-check=full --errors-for-leak-kinds=all)."""
import shutil
import subprocess

import pytest

from plant import native

from .native_loader import NATIVE, ROOT

pytestmark = pytest.mark.slow      # compiles the C driver and runs it under valgrind

SOURCES = [ROOT / "tests" / "c_native" / "driver.c"] + [NATIVE / f"{s}.c" for s in (
    "riccati", "lqr", "plant_setup", "eigen", "plant_checks", "rigid_fit", "slow_setup", "fast_setup",
    "controller_checks")] + \
    [ROOT / "plant" / "kernel.c"]


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    cc = native.find_compiler()
    if cc is None:
        pytest.skip("no C compiler found (set CC, or install cc/gcc/clang)")
    exe = tmp_path_factory.mktemp("driver") / "driver"
    cmd = [cc, "-std=c99", "-O1", "-g", "-ffp-contract=off", f"-I{ROOT}", "-o", str(exe), *map(str, SOURCES), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return exe


def test_driver_runs(driver):
    proc = subprocess.run([str(driver)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "l2=-1.0: must be > 0" in proc.stdout and "largest stable hold" in proc.stdout
    assert "R: must be positive definite (min eigenvalue 0)" in proc.stdout


def test_driver_is_clean_under_valgrind(driver):
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind not found")
    proc = subprocess.run([valgrind, "--error-exitcode=1", "--leak-check=full", "--errors-for-leak-kinds=all", "-q",
                           str(driver)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
