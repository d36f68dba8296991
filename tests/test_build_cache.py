"""Reproducible FMUs and SSPs, and the build cache (fmus/build.py, fmus/build_cache.py,
orchestrator/runs.py `build`).

The slow tests build in temporary copies of the repository's packages (never editing the real
sources): two copies in two folders give byte-identical FMUs and SSPs; a second build reuses;
an edited bundled source or kernel rebuilds; --force rebuilds.
"""
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fmus import build as fmu_build
from fmus import build_cache
from orchestrator.scenarios import SCENARIOS

N_SSPS = len(SCENARIOS)     # one SSP per shipped scenario

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("plant", "controllers", "fmus", "orchestrator")


def copy_repo(dst: Path) -> Path:
    """The packages a build reads, copied to dst (no __pycache__)."""
    for name in PACKAGES:
        shutil.copytree(REPO / name, dst / name, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def run_build(checkout: Path, build_dir: Path, *args, windows: bool = True) -> str:
    """`spacerobot build` run in `checkout` (its packages shadow the installed ones); the
    build's one-line summary. windows=False: no Windows binaries in the native FMUs (the
    cross-compiled DLLs are half a native build's time; tests/test_windows_binaries.py covers
    them and their cache key)."""
    env = {k: v for k, v in os.environ.items() if k != "SOURCE_DATE_EPOCH"}
    if not windows:
        env["SPACEROBOT_MINGW_CC"] = "none"
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "--build-dir", str(build_dir), "build", *args],
                          cwd=checkout, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith(f"{build_dir}/: ")]
    assert len(lines) == 1, proc.stderr[-3000:]
    return lines[0]


def built_files(build_dir: Path):
    return sorted(build_dir.glob("fmus/*.fmu")) + sorted(build_dir.glob("ssp/*.ssp"))


# ------------------------------------------------------------------------------ quick
def test_guid_zip_order_stamps_and_modes_are_content_derived(fmu_dir):
    for path in sorted(fmu_dir.glob("*.fmu")):
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            members = [(i.filename, zf.read(i), i.compress_type) for i in infos]
        names = [i.filename for i in infos]
        assert names == sorted(names), path.name
        assert {i.date_time for i in infos} == {build_cache.zip_date_time()}, path.name
        for i in infos:
            mode = 0o755 if i.filename.startswith("binaries/") else 0o644
            assert (i.external_attr >> 16, i.create_system) == (0o100000 | mode, 3), (path.name, i.filename)
        md = dict((n, d) for n, d, _ in members)["modelDescription.xml"].decode()
        assert "generationDateAndTime" not in md          # SOURCE_DATE_EPOCH unset in this session
        guid = re.search(r'<fmiModelDescription\b[^>]*\sguid="([^"]*)"', md).group(1)
        assert guid == fmu_build.content_guid(members), path.name


def test_content_guid_changes_with_any_member_and_ignores_its_own_field():
    md = b'<fmiModelDescription fmiVersion="2.0" guid="%s" generationDateAndTime="%s"/>'
    members = [("modelDescription.xml", md % (b"x", b"2026-01-01T00:00:00Z"), 0), ("resources/a.py", b"a = 1\n", 0)]
    g = fmu_build.content_guid(members)
    assert fmu_build.content_guid([("modelDescription.xml", md % (b"y", b"2027-02-02T00:00:00Z"), 0),
                                   members[1]]) == g
    assert fmu_build.content_guid([members[0], ("resources/a.py", b"a = 2\n", 0)]) != g
    assert fmu_build.content_guid([members[0], ("resources/b.py", b"a = 1\n", 0)]) != g
    assert fmu_build.content_guid(members + [("binaries/linux64/x.so", b"\0", 0)]) != g


def test_zip_stamp_follows_source_date_epoch(monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    assert build_cache.zip_date_time() == (2023, 11, 14, 22, 13, 20)
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")            # before 1980: the zip format's first day
    assert build_cache.zip_date_time() == (1980, 1, 1, 0, 0, 0)
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    with pytest.raises(SystemExit, match="SOURCE_DATE_EPOCH='yesterday'"):
        build_cache.zip_date_time()


def test_input_key_covers_what_each_fmu_bundles(tmp_path, monkeypatch):
    repo = copy_repo(tmp_path / "checkout")
    tools = fmu_build.toolchain()

    def keys():
        return {n: fmu_build.input_key(s, tools, repo) for n, s in fmu_build.FMUS.items()}

    def append(rel: str, text: str) -> None:
        with open(repo / rel, "a") as f:
            f.write(text)

    base = keys()
    assert len(set(base.values())) == len(base)
    controller_users = {n for n, s in fmu_build.FMUS.items() if "controllers" in s.packages}
    assert controller_users and "SpaceRobotPlant" not in controller_users
    cases = [("controllers/dsc.py", "\n# edited\n", controller_users),
             ("controllers/kernel.c", "\n/* edited */\n", controller_users),
             ("plant/kernel_common.h", "\n/* edited */\n", set(fmu_build.FMUS)),
             ("plant/model.py", "\n# edited\n", set(fmu_build.FMUS)),
             ("fmus/dead_zone_fmu.py", "\n# edited\n", {"DeadZoneActuator"}),
             ("fmus/base.py", "\n# edited\n", set(fmu_build.FMUS)),
             ("fmus/build.py", "\n# edited\n", set(fmu_build.FMUS)),
             ("orchestrator/cli.py", "\n# edited\n", set())]        # not in an FMU
    for rel, text, expected in cases:
        append(rel, text)
        now = keys()
        assert {n for n in now if now[n] != base[n]} == expected, rel
        base = now
    (repo / "controllers" / "new_module.py").write_text("x = 1\n")     # a new bundled file
    now = keys()
    assert {n for n in now if now[n] != base[n]} == controller_users
    spec = fmu_build.FMUS["SlowController"]
    key = fmu_build.input_key(spec, tools, repo)
    assert fmu_build.input_key(spec, fmu_build.toolchain(compile_kernels=False), repo) != key
    from plant import native
    monkeypatch.setattr(native, "CFLAGS", native.CFLAGS + ("-O3",))
    assert fmu_build.input_key(spec, fmu_build.toolchain(), repo) != key
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    assert fmu_build.input_key(spec, tools, repo) != key


def test_manifest_trusts_a_file_only_as_written(tmp_path):
    (tmp_path / "a.fmu").write_bytes(b"one")
    m = build_cache.Manifest(tmp_path)
    assert not m.fresh("a.fmu", "k")
    m.record("a.fmu", "k", inputs="i")
    m.save()
    m = build_cache.Manifest(tmp_path)
    assert m.fresh("a.fmu", "k") and not m.fresh("a.fmu", "other key")
    (tmp_path / "a.fmu").write_bytes(b"two")                # replaced behind the cache's back
    assert not m.fresh("a.fmu", "k")
    assert m.why_stale({"a.fmu": "k"}, {"a.fmu": "i"}) == "changed since built: a.fmu"
    assert m.why_stale({"a.fmu": "k"}, {"a.fmu": "j"}) == "inputs changed: a"
    (tmp_path / "manifest.json").write_text("{not json")
    assert build_cache.Manifest(tmp_path).entries == {}


# ------------------------------------------------------------------------------ slow: real builds
@pytest.fixture(scope="module")
def first_build(tmp_path_factory):
    """A copy of the packages and its cold build, made the way `run` and `sweep` call it (in
    process), also reporting which orchestrator modules the build imported."""
    root = tmp_path_factory.mktemp("buildcache")
    checkout = copy_repo(root / "a" / "checkout")
    build_dir = root / "a" / "build"
    code = ("import sys; from pathlib import Path; from orchestrator.runs import build; "
            f"build(Path({str(build_dir)!r}), quiet=True); "
            "print(' '.join(sorted(m for m in sys.modules if m.startswith('orchestrator'))))")
    env = {k: v for k, v in os.environ.items() if k != "SOURCE_DATE_EPOCH"}
    proc = subprocess.run([sys.executable, "-c", code], cwd=checkout, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"5 FMUs built (nothing built here yet); {N_SSPS} SSPs packed" in proc.stderr
    return checkout, build_dir, proc.stdout.split()


@pytest.mark.slow
def test_two_builds_in_two_folders_are_byte_identical(first_build, tmp_path):
    checkout, build_dir, _ = first_build
    other = copy_repo(tmp_path / "elsewhere" / "other checkout")
    other_build = tmp_path / "b"
    run_build(other, other_build)
    files = built_files(build_dir)
    assert [p.name for p in files] == [p.name for p in built_files(other_build)] and len(files) == 5 + N_SSPS
    for p in files:
        assert p.read_bytes() == (other_build / p.relative_to(build_dir)).read_bytes(), p.name


@pytest.mark.slow
def test_the_build_key_covers_the_modules_that_make_the_references(first_build):
    from orchestrator import runs
    _, _, imported = first_build
    allowed = {"orchestrator", "orchestrator.cli"} | {f"orchestrator.{m}" for m in runs._REFERENCE_MODULES}
    assert set(imported) <= allowed, set(imported) - allowed


@pytest.mark.slow
def test_cache_reuses_and_rebuilds_on_an_edited_source_or_kernel_and_on_force(first_build):
    checkout, build_dir, _ = first_build
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in built_files(build_dir)}
    assert run_build(checkout, build_dir, windows=False) == f"{build_dir}/: 5 FMUs and {N_SSPS} SSPs up to date"
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in built_files(build_dir)} == before

    with open(checkout / "controllers" / "dsc.py", "a") as f:           # a source the controllers bundle
        f.write("\nEDITED_FOR_THE_CACHE_TEST = 1\n")
    line = run_build(checkout, build_dir, windows=False)
    assert re.fullmatch(rf"{re.escape(str(build_dir))}/: 5 FMUs built \(inputs changed: Reference, SlowController, "
                        rf"FastController, DeadZoneActuator\); {N_SSPS} SSPs packed \(\d+\.\d s\)", line), line
    with zipfile.ZipFile(build_dir / "fmus" / "SlowController.fmu") as zf:
        assert b"EDITED_FOR_THE_CACHE_TEST" in zf.read("resources/srfmu_slowcontroller/controllers/dsc.py")
    with zipfile.ZipFile(build_dir / "ssp" / "paper_wAFA.ssp") as zf:
        assert zf.read("resources/SlowController.fmu") == (build_dir / "fmus" / "SlowController.fmu").read_bytes()

    with open(checkout / "controllers" / "kernel.c", "a") as f:          # the controllers' kernel
        f.write("\nint sr_edited_for_the_cache_test(void) { return 1; }\n")
    line = run_build(checkout, build_dir, windows=False)
    assert "5 FMUs built (inputs changed: Reference, SlowController, FastController, DeadZoneActuator)" in line
    with zipfile.ZipFile(build_dir / "fmus" / "FastController.fmu") as zf:
        lib = [n for n in zf.namelist() if n.startswith("resources/srfmu_fastcontroller/controllers/")
               and n.endswith(".so")]
        assert lib and b"sr_edited_for_the_cache_test" in zf.read(lib[0])

    assert run_build(checkout, build_dir, windows=False).endswith("up to date")
    line = run_build(checkout, build_dir, "--force", windows=False)
    assert f"5 FMUs built (--force); {N_SSPS} SSPs packed" in line
