"""Shared fixtures: FMUs are built once per test session from the sources, into a temporary
folder (never the repository's build/ output, so a stale FMU can never be tested)."""
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    from fmus.build import build_all
    out = tmp_path_factory.mktemp("fmus")
    build_all(out_dir=out, quiet=True)
    return out
