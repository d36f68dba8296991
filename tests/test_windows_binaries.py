"""The native FMUs' Windows binaries (binaries/win64/<id>.dll for FMI 2.0, binaries/x86_64-windows
for FMI 3.0; fmus/native_windows.py), cross-compiled with mingw-w64 and run under Wine.

The C hosts (FMI 2.0: tests/c_host/host.c, the Linux tests' host; FMI 3.0: tests/c_host_win/host3.c)
are cross-compiled the same way (with the dlopen shim tests/c_host_win/dlfcn.h) and run under wine64
on each DLL: instantiate, initialize, 100 steps, state get/set/serialize/deserialize with both
replays equal to the run bitwise, terminate, free; the printed outputs (%.17g, mingw's C99 printf)
against the same host's, compiled with gcc, on the Linux binary of the same FMU.

Tolerance 1e-12 relative: the same C with the same flags (-O2 -ffp-contract=off
-fno-builtin-pow), so every +, *, / and sqrt is the same IEEE operation; only the maths library
differs (mingw-w64's sin, cos, exp, pow against glibc's, either may be off by an ulp), and an ulp
in one call grows little over 100 steps of 1 ms. Relative to each output's largest magnitude over
the run (a value crossing zero has no relative error of its own).

Wine: a prefix of the session's own in its temporary folder (its creation takes ~5-10 s: the Wine
tests are slow-marked; CI runs them), WINEDEBUG=-all, Mono and Gecko off (no installer dialogs).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmus import native_build, native_windows
from orchestrator.fmu import read_fmu
from plant import native

pytestmark = pytest.mark.fmu

REPO = Path(__file__).resolve().parent.parent
MODELS = tuple(native_build.MODELS)
H = 1e-3
N = 100
RTOL = 1e-12            # (module docstring)
# the libraries a DLL may import: the Windows system's (the C runtime as msvcrt or the UCRT's api sets)
SYSTEM_DLLS = re.compile(r"^(kernel32|msvcrt|ucrtbase|api-ms-win-[a-z0-9-]+)\.dll$", re.I)
# input values by name (every input of the five FMUs; held for the run) and the parameters set
INPUTS = {"q0": -0.8, "q1": 1.7, "q2": 1.3, "dq0": 0.01, "dq1": -0.2, "dq2": -1.5, "qd0": -0.785, "qd1": 1.57,
          "qd2": 1.047, "dqd0": 0.0, "dqd1": 0.1, "dqd2": -0.1, "xi1_1": 0.01, "xi1_2": -0.002, "xi2_1": 0.004,
          "xi2_2": 0.001, "chi": 0.002, "dxi1_1": 0.05, "dxi1_2": -0.01, "dxi2_1": 0.02, "dxi2_2": 0.0, "dchi": 0.01,
          "tau_c0": 7.0, "tau_c1": 3.5, "tau_c2": -9.0, "tau_f0": 0.5, "tau_f1": 1.0, "tau_f2": -2.0,
          "tau0": 0.5, "tau1": 2.0, "tau2": -1.0}
PARAMS = {"Reference": {"profile": 1, "duration": 0.05}}
FMI = ("2.0", "3.0")
HOSTS = {"2.0": REPO / "tests" / "c_host" / "host.c", "3.0": REPO / "tests" / "c_host_win" / "host3.c"}


def find_wine():
    """wine64 (Debian's wine64 package puts it in /usr/lib/wine), else wine, or None."""
    for name in ("wine64", "wine"):
        if shutil.which(name):
            return shutil.which(name)
    return "/usr/lib/wine/wine64" if os.access("/usr/lib/wine/wine64", os.X_OK) else None


def _cross():
    cc = native_windows.find_cross_compiler()
    if cc is None:
        pytest.skip(f"no mingw-w64 cross compiler ({native_windows.CROSS_CC}; Debian package gcc-mingw-w64-x86-64)")
    return cc


def _unzip(path, folder):
    with zipfile.ZipFile(path) as z:
        z.extractall(folder)
    return folder


@pytest.fixture(scope="module")
def built(native_builds):
    """{fmi: {model: FMU}}: the five native FMUs of each standard with their Windows binaries
    (the session's build, tests/conftest.py `native_builds`)."""
    _cross()
    folders = {"2.0": "native", "3.0": "fmi3"}
    return {fmi: {m: native_builds / "fmus" / folders[fmi] / f"{m}.fmu" for m in MODELS} for fmi in FMI}


def _compile_host(cc, source, out, windows):
    flags = (["-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc", f"-I{REPO / 'tests' / 'c_host_win'}"] if windows
             else [])
    res = subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O1", *flags,
                          f"-I{REPO / 'fmus' / 'native' / 'include'}", "-o", str(out), str(source)]
                         + ([] if windows else ["-ldl"]), capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return out


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    """{fmi: (Linux host, Windows host.exe)}: the C hosts compiled with gcc and with mingw-w64."""
    cc = _cross()
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    folder = tmp_path_factory.mktemp("hosts")
    return {fmi: (_compile_host("gcc", source, folder / f"host{fmi[0]}", False),
                  _compile_host(cc, source, folder / f"host{fmi[0]}.exe", True)) for fmi, source in HOSTS.items()}


@pytest.fixture(scope="module")
def wine(hosts, tmp_path_factory):
    """(wine command, environment) with a fresh Wine prefix of this module's own."""
    wine64 = find_wine()
    if wine64 is None:
        pytest.skip("no wine64 (Debian package wine64)")
    folder = tmp_path_factory.mktemp("wine")
    env = dict(os.environ, WINEPREFIX=str(folder / "prefix"), WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")
    env.pop("DISPLAY", None)
    first = subprocess.run([wine64, str(hosts["2.0"][1])], capture_output=True, text=True, env=env, timeout=300)
    assert first.returncode == 2 and "usage:" in first.stderr, first.stderr     # (creates the prefix)
    yield wine64, env
    server = shutil.which("wineserver") or "/usr/lib/wine/wineserver"
    if os.access(server, os.X_OK):
        subprocess.run([server, "-k"], env=env, capture_output=True, timeout=60)     # this prefix's server only


def _host_args(md, n):
    """The host arguments after FMU_DIR: MODEL_ID GUID-or-token N STEP PARAMS INPUTS OUTPUTS state
    (fmpy's read_model_description gives the FMI 3.0 instantiation token as guid)."""
    vr = {v.name: v.valueReference for v in md.modelVariables}
    params = ",".join(f"i{vr[k]}={x}" if isinstance(x, int) else f"{vr[k]}={x!r}"
                      for k, x in PARAMS.get(md.modelName, {}).items())
    inputs = ",".join(f"{v.valueReference}={INPUTS[v.name]!r}" for v in md.modelVariables if v.causality == "input")
    outputs = ",".join(str(v.valueReference) for v in md.modelVariables if v.causality == "output")
    return [md.coSimulation.modelIdentifier, md.guid, str(n), repr(H), params, inputs, outputs, "state"]


def _rows(stdout):
    return np.array([[float(x) for x in line.split()] for line in stdout.splitlines() if line.strip()])


def _objdump(cc):
    tool = cc[:-len("gcc")] + "objdump" if cc.endswith("gcc") else None
    return tool if tool and shutil.which(tool) else shutil.which("x86_64-w64-mingw32-objdump")


# ------------------------------------------------------------------ quick (no Wine)
def test_without_cross_compiler_one_line_and_no_windows_binary(fmu_dir, tmp_path, monkeypatch, capsys):
    """No mingw-w64: the Linux FMU as before (no binaries/win64), one line saying so; with it, a
    DLL and a different GUID (the cross tool chain is in the GUID, so in the build cache's key)."""
    _cross()
    monkeypatch.setattr(native_windows, "_said", False)
    monkeypatch.setenv(native_windows.ENV_CC, "none")
    py = fmu_dir / "Reference.fmu"
    without_key = native_build.input_key("Reference", py, native.find_compiler())
    path = native_build.build_model("Reference", py, tmp_path / "without")
    assert native_windows.start(["cc", "-o", "x"], tmp_path, "Other").members() == []      # (said once)
    assert capsys.readouterr().err.strip().splitlines() == [
        f"note: SPACEROBOT_MINGW_CC='none': {native_windows.NO_WINDOWS}"]
    monkeypatch.setenv(native_windows.ENV_CC, "no-such-mingw")
    assert native_windows.no_cross_note() == (f"note: SPACEROBOT_MINGW_CC='no-such-mingw' is not a program on "
                                              f"PATH: {native_windows.NO_WINDOWS}")
    assert not [n for n in zipfile.ZipFile(path).namelist() if "win64" in n]
    monkeypatch.delenv(native_windows.ENV_CC)
    assert native_build.input_key("Reference", py, native.find_compiler()) != without_key


def test_cache_key_covers_the_cross_tool_chain(fmu_dir, monkeypatch):
    """A new mingw-w64 (another version line or other libraries) is a new key: the FMU is rebuilt."""
    cc = _cross()
    py = fmu_dir / "DeadZoneActuator.fmu"
    key = native_build.input_key("DeadZoneActuator", py, native.find_compiler())
    monkeypatch.setitem(native_windows._identity, cc, native_windows.toolchain_identity(cc) + " (another)")
    assert native_build.input_key("DeadZoneActuator", py, native.find_compiler()) != key


def test_dll_cache_key_is_every_source_file_the_command_and_the_tool_chain(tmp_path, monkeypatch):
    cc = _cross()
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "m.c").write_text("int x;\n")
    cmd, out = [cc, "-O2", "-o", str(tmp_path / "a.dll"), "models/m.c"], tmp_path / "a.dll"
    key = native_windows._cache_path(tmp_path, cmd, out, cc)
    assert native_windows._cache_path(tmp_path, cmd[:2] + ["-o", str(tmp_path / "b.dll")] + cmd[4:],
                                      tmp_path / "b.dll", cc) == key          # (the output's name is not in it)
    (tmp_path / "models" / "m.c").write_text("int y;\n")
    changed = native_windows._cache_path(tmp_path, cmd, out, cc)
    assert changed != key
    assert native_windows._cache_path(tmp_path, cmd + ["-g"], out, cc) != changed
    monkeypatch.setitem(native_windows._identity, cc, "another mingw-w64")
    assert native_windows._cache_path(tmp_path, cmd, out, cc) != changed


def test_failing_cross_compiler_is_a_build_error_naming_it(fmu_dir, tmp_path, monkeypatch):
    _cross()
    monkeypatch.setenv(native_windows.ENV_CC, "false")       # runs, fails, says nothing
    with pytest.raises(native_build.NativeBuildError, match=r"^binaries/win64/Reference\.dll: \S*false -O2 .* failed"):
        native_build.build_model("Reference", fmu_dir / "Reference.fmu", tmp_path)
    assert not (tmp_path / "Reference.fmu").exists()


# ------------------------------------------------------------------ the five DLLs (slow: five native builds, Wine)
@pytest.mark.slow
def test_dlls_import_only_windows_system_libraries_and_export_only_the_fmi_functions(built, tmp_path):
    objdump = _objdump(_cross())
    assert objdump, "no x86_64-w64-mingw32-objdump (Debian package binutils-mingw-w64-x86-64)"
    seen = set()
    for fmi, fmus in built.items():
        linux, windows = native_build.STANDARDS[fmi].platform, native_windows.PLATFORMS[fmi]
        prefix = "fmi" + fmi[0]
        for model, path in fmus.items():
            with zipfile.ZipFile(path) as z:
                assert sorted(n for n in z.namelist() if n.startswith("binaries/")) == [
                    f"binaries/{linux}/{model}.so", f"binaries/{windows}/{model}.dll"]
            dll = _unzip(path, tmp_path / fmi / model) / "binaries" / windows / f"{model}.dll"
            dump = subprocess.run([objdump, "-p", str(dll)], capture_output=True, text=True, check=True).stdout
            imports = re.findall(r"DLL Name: (\S+)", dump)
            assert imports and all(SYSTEM_DLLS.match(d) for d in imports), (fmi, model, imports)
            seen.update(imports)
            table = dump.split("[Ordinal/Name Pointer] Table", 1)[1].split("\n\n", 1)[0]
            exported = re.findall(r"\]\s+(\S+)", table)
            assert prefix + "DoStep" in exported and all(e.startswith(prefix) for e in exported), (model, exported)
    print("DLL imports:", sorted(seen))


@pytest.mark.slow
def test_wine_host_runs_each_dll_as_the_linux_host_runs_the_so(built, hosts, wine, tmp_path):
    wine64, env = wine
    worst = {}
    for fmi, fmus in built.items():
        linux_host, windows_host = hosts[fmi]
        for model, path in fmus.items():
            folder = _unzip(path, tmp_path / fmi / model)
            args = _host_args(read_fmu(path), N)
            lin = subprocess.run(["env", "-i", str(linux_host), str(folder), *args], capture_output=True,
                                 text=True, timeout=120)
            assert lin.returncode == 0, (fmi, model, lin.stderr)
            win = subprocess.run([wine64, str(windows_host), "Z:" + str(folder), *args], capture_output=True,
                                 text=True, env=env, timeout=120)
            assert win.returncode == 0, (fmi, model, win.stderr)
            assert "both replays equal the run bitwise" in win.stderr, (fmi, model, win.stderr)
            a, b = _rows(lin.stdout), _rows(win.stdout)
            assert a.shape == b.shape == (N + 1, 1 + len(args[6].split(","))), (fmi, model, a.shape, b.shape)
            assert np.array_equal(a[:, 0], b[:, 0]) and np.all(np.isfinite(b))
            assert np.ptp(a[:, 1:]) > 0, model          # (a run that moves: the comparison can fail)
            scale = np.max(np.abs(a[:, 1:]), axis=0)
            scale[scale == 0] = 1.0
            worst[fmi, model] = rel = np.max(np.abs(b[:, 1:] - a[:, 1:]) / scale)
            assert rel <= RTOL, (fmi, model, rel)
    # a refusal: the message formatted by the DLL (mingw's C99 printf) is the Linux library's
    path = built["2.0"]["DeadZoneActuator"]
    folder, args = tmp_path / "2.0" / "DeadZoneActuator", _host_args(read_fmu(path), N)
    args[4] = "0=1.0"                                   # b_l1 = 1.0: must be < 0
    lin = subprocess.run([str(hosts["2.0"][0]), str(folder), *args], capture_output=True, text=True, timeout=120)
    win = subprocess.run([wine64, str(hosts["2.0"][1]), "Z:" + str(folder), *args], capture_output=True, text=True,
                         env=env, timeout=120)
    said = [[line.strip() for line in r.stderr.splitlines() if line.startswith("[")] for r in (lin, win)]
    assert lin.returncode == win.returncode == 1 and said[0] == said[1], said
    assert "initialization rejected: b_l1=1.0" in said[1][0], said
    print("worst relative difference Wine vs Linux:", {f"{m} {f}": f"{r:.3g}" for (f, m), r in worst.items()})
