#!/usr/bin/env python3
"""Rewrite the committed reference trajectories in tests/data/reference/ from the current
sources (what they hold and how they are compared: tests/reference_data.py).

    .venv/bin/python scripts/regenerate_reference_data.py

Builds the FMUs and the shipped SSPs into a temporary folder, runs each FMU alone on its
validation inputs and 0.2 s of each shipped scenario, and writes the CSV files. Run it only
when a change of the numbers is intended, review `git diff tests/data/`, and say in the commit
why the numbers changed.
"""
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def main() -> int:
    from fmus.build import build_all
    from orchestrator import scenarios
    from tests import reference_data as rd
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir, ssp_dir = Path(tmp) / "fmus", Path(tmp) / "ssp"
        build_all(out_dir=fmu_dir, quiet=True)
        scenarios.build_ssps(fmu_dir, ssp_dir)
        tables = rd.generate(fmu_dir, ssp_dir)
    total = 0
    for kind, named in tables.items():
        for name, (names, rows) in named.items():
            path = rd.DATA / kind / f"{name}.csv"
            rd.write_csv(path, names, rows)
            total += path.stat().st_size
            print(f"{path.relative_to(REPO)}: {rows.shape[0]} rows, {len(names)} columns")
    print(f"{total / 1000:.0f} kB in {rd.DATA.relative_to(REPO)}; review with git diff")
    return 0


if __name__ == "__main__":
    sys.exit(main())
