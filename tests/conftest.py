"""Shared fixtures and markers.

- `fmu_dir`: the FMUs built once per test session from the sources, into a temporary folder
  (never the repository's build/ output, so a stale FMU can never be tested);
- `ssp_dir`: the shipped scenarios packed with those FMUs.

Markers (pyproject.toml, --strict-markers): `fmu` (uses built FMUs; set automatically for every
test that uses `fmu_dir`), `cosim` (runs whole co-simulations; set for every test that uses
`ssp_dir`), `slow` (takes more than ~10 s on its own). `-m "not slow"` gives a quick run.
RuntimeWarning is an error (pyproject.toml) unless a test expects it (pytest.warns).
"""
import os
import sys
from pathlib import Path

# one BLAS thread, as the orchestrator sets it (orchestrator/__init__.py), before numpy loads
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    from fmus.build import build_all
    out = tmp_path_factory.mktemp("fmus")
    build_all(out_dir=out, quiet=True)
    return out


@pytest.fixture(scope="session")
def ssp_dir(fmu_dir, tmp_path_factory):
    from orchestrator import scenarios
    out = tmp_path_factory.mktemp("ssp")
    scenarios.build_ssps(fmu_dir, out)
    return out


def pytest_collection_modifyitems(config, items):
    for item in items:
        names = getattr(item, "fixturenames", ())
        if "fmu_dir" in names:
            item.add_marker(pytest.mark.fmu)
        if "ssp_dir" in names:
            item.add_marker(pytest.mark.cosim)
