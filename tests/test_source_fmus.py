"""Source FMUs (issue 20): every native FMU, FMI 2.0 and FMI 3.0, carries the C sources of its
binary under sources/ (declared by <SourceFiles> in the FMI 2.0 model description, by
sources/buildDescription.xml in FMI 3.0), so that a user on another platform builds the binary.

The test does what such a user does: the FMU unzipped, binaries/ removed, the platform binary
built from sources/ with fmpy's own tool (fmpy.build.build_platform_binary: CMake, from the pip
package `cmake` of the test extra; its Release flags, not ours), zipped again, and `spacerobot
validate` on it: the validation kit inside, the kit's tolerance (1e-9 of each output's range,
orchestrator/validation/tolerances.py; another compiler's flags change no more than round-off).
Each model once, both wrappers among them (a CMake build takes ~10 s here)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile

import pytest

from fmus import native_build
from orchestrator.cli import main

pytestmark = pytest.mark.slow      # builds the native FMUs, then one CMake build per case (~10 s each)
# (folder under build/fmus, model): every model once, each standard's wrapper on at least two
CASES = [("fmi3", "SpaceRobotPlant"), ("fmi3", "DeadZoneActuator"), ("fmi3", "Reference"),
         ("native", "FastController"), ("native", "SlowController")]


@pytest.fixture(scope="module")
def build(native_builds):
    """The native FMI 2.0 and FMI 3.0 FMUs as `spacerobot build` makes them, with their kits (the
    session's, tests/conftest.py `native_builds`)."""
    return native_builds / "fmus"


def _cmake_path() -> str:
    """PATH with the cmake of the `cmake` package (the test extra) first: fmpy calls `cmake`."""
    try:
        import cmake
    except ImportError:
        pytest.skip("the cmake package is not installed (pip install -e '.[test]')")
    return cmake.CMAKE_BIN_DIR + os.pathsep + os.environ.get("PATH", "")


@pytest.mark.parametrize("kind, model", CASES)
def test_binary_rebuilt_from_the_fmus_sources_by_fmpy_passes_validation(build, tmp_path, capsys, kind, model):
    fmu = build / kind / f"{model}.fmu"
    fmi = "2.0" if kind == "native" else "3.0"
    unzipped = tmp_path / "fmu"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzipped)
        names = z.namelist()
    # the sources it declares are all there (and the FMI 2.0 model description declares them)
    assert {f"sources/{f}" for f in native_build.source_files(model, fmi)} <= set(names)
    assert ("sources/buildDescription.xml" in names) == (fmi == "3.0")
    shutil.rmtree(unzipped / "binaries")
    env = dict(os.environ, PATH=_cmake_path())
    (tmp_path / "cmake").mkdir()
    res = subprocess.run([sys.executable, "-c", "import sys; from fmpy.build import build_platform_binary; "
                          "build_platform_binary(sys.argv[1], sys.argv[2])", str(unzipped), str(tmp_path / "cmake")],
                         capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    platform = native_build.STANDARDS[fmi].platform
    assert sorted(p.relative_to(unzipped).as_posix() for p in (unzipped / "binaries").rglob("*.so")) == \
        [f"binaries/{platform}/{model}.so"]
    rebuilt = tmp_path / f"{model}.fmu"
    with zipfile.ZipFile(rebuilt, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(unzipped.rglob("*")):
            if path.is_file():
                z.write(path, path.relative_to(unzipped).as_posix())
    try:
        main(["validate", str(rebuilt)])
        code = 0
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr().out
    assert code == 0, out
    assert out.splitlines()[-1].startswith(f"PASS: {model}: ") and "in the FMU" in out
