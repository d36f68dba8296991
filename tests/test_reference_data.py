"""The FMUs' numbers against the committed reference trajectories (tests/data/reference/).

What the files hold, how they were made and the tolerances with their reasons:
tests/reference_data.py. When a change of the numbers is intended, regenerate them with
`.venv/bin/python scripts/regenerate_reference_data.py` and explain the diff in the commit.
"""
import pytest

from tests import reference_data as rd

REGENERATE = "if the change is intended: .venv/bin/python scripts/regenerate_reference_data.py"


@pytest.fixture(scope="module")
def generated(fmu_dir, ssp_dir):
    return rd.generate(fmu_dir, ssp_dir)


def _files(kind):
    return sorted(p.stem for p in (rd.DATA / kind).glob("*.csv"))


def test_every_fmu_and_scenario_has_its_file(generated):
    from orchestrator import scenarios, validation
    assert _files("components") == sorted(validation.MODELS)
    assert _files("scenarios") == sorted(scenarios.SCENARIOS)
    assert sum(p.stat().st_size for p in rd.DATA.rglob("*.csv")) < 300_000       # small, reviewable


@pytest.mark.parametrize("kind,name", [("components", n) for n in _files("components")]
                         + [("scenarios", n) for n in _files("scenarios")])
def test_numbers_equal_the_committed_reference(generated, kind, name):
    want = rd.read_csv(rd.DATA / kind / f"{name}.csv")
    bad = rd.mismatches(generated[kind][name], want)
    assert not bad, f"{kind}/{name}.csv: " + "; ".join(bad) + f" ({REGENERATE})"


def test_the_comparison_sees_a_small_change():
    """A 1e-7 relative change of one value in one column is reported, naming the column."""
    names, rows = rd.read_csv(rd.DATA / "scenarios" / "paper_wAFA.csv")
    changed = rows.copy()
    changed[20, 3] *= 1 + 1e-7
    assert rd.mismatches((names, rows), (names, rows)) == []
    bad = rd.mismatches((names, changed), (names, rows))
    assert len(bad) == 1 and bad[0].startswith(names[2] + ":"), bad
