"""What a host other than our master needs to run the FMUs, and the external masters we test.

Our FMUs embed this Python (pythonfmu). A host that is not this Python must therefore provide:
the base Python as PYTHONHOME, a site-packages with numpy and scipy (this venv's) on
PYTHONPATH, and libpython in the global symbol scope (LD_PRELOAD, or dlopen RTLD_GLOBAL
before the FMU). `host_environment()` computes exactly that for the Python running it;
`spacerobot host-env` prints it as shell assignments (docs/hosts.md).

Ecos (PyPI `ecospy`, the `external` extra): its binaries need libtbb.so.12, which ecospy does
not declare; the `tbb` wheel provides it in <prefix>/lib. `import_ecospy()` loads it before
ecospy (RTLD_GLOBAL, found through the tbb distribution's own file list, so it works for
venv, --user and system installs alike); `ecos_command()` is the `ecos` command-line tool with
the environment it needs (the wheel ships it without the execute bit); `spacerobot ecos ARGS`
runs it so. Ecos unpacks every SSP it loads into `$TMPDIR/ecos_ssp_<uuid>` (4.7 MB for ours) and
never removes it, nor the `ecos_<model>_<uuid>` folder of an FMU when it crashes: both entry
points give Ecos a private TMPDIR (`ecos_tempdir()`) that is removed when the process exits.
"""
from __future__ import annotations

import argparse
import atexit
import ctypes
import importlib.util
import os
import shutil
import stat
import subprocess
import sys
import sysconfig
import tempfile
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from fmpy.ssp.ssd import Parameter, ParameterSet

from .ssp import read_ssp


def libpython() -> Optional[Path]:
    """The shared libpython of this interpreter (None for a statically linked Python)."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return None
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    for d in (sysconfig.get_config_var("LIBDIR"), sys.base_prefix + "/lib"):
        if d and name and (Path(d) / name).is_file():
            return Path(d) / name
    return None


def host_environment(preload: bool = True) -> Dict[str, str]:
    """The environment a non-Python host needs for our FMUs (module docstring)."""
    env = {"PYTHONHOME": sys.base_prefix, "PYTHONPATH": sysconfig.get_paths()["purelib"]}
    lib = libpython()
    if preload and lib is not None:
        env["LD_PRELOAD"] = str(lib)
    return env


def tbb_library() -> Optional[Path]:
    """libtbb.so.12 from the installed `tbb` distribution, or None."""
    try:
        files = distribution("tbb").files or []
    except PackageNotFoundError:
        return None
    for f in files:
        if f.name == "libtbb.so.12":
            path = Path(f.locate()).resolve()
            if path.is_file():
                return path
    return None


_ECOS_TMP: Optional[Path] = None


def ecos_tempdir() -> Path:
    """A private temporary folder for what Ecos unpacks (module docstring), made once per
    process and removed with everything in it when the process exits."""
    global _ECOS_TMP
    if _ECOS_TMP is None or not _ECOS_TMP.is_dir():
        _ECOS_TMP = Path(tempfile.mkdtemp(prefix="spacerobot-ecos-"))
        atexit.register(shutil.rmtree, _ECOS_TMP, True)
    return _ECOS_TMP


def import_ecospy():
    """ecospy, with libtbb loaded first; ImportError saying what is missing otherwise. Sets
    TMPDIR of this process to `ecos_tempdir()` (Python's own `tempfile` keeps the folder it
    had already chosen), so that what Ecos unpacks is removed at exit."""
    tempfile.gettempdir()           # fixed before TMPDIR changes: tempfile users are not affected
    os.environ["TMPDIR"] = str(ecos_tempdir())
    lib = tbb_library()
    if lib is not None:
        ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
    try:
        import ecospy        # an optional dependency (the `external` extra), loaded after libtbb
    except OSError as exc:          # the library ecospy's binaries need is not there
        raise ImportError(f"ecospy cannot load its binaries ({exc}); install the external extra "
                          f"(pip install -e '.[external]'), which brings libtbb through the tbb wheel") from None
    return ecospy


def ecos_command() -> Tuple[List[str], Dict[str, str]]:
    """(argv prefix, environment) of the `ecos` command-line tool from ecospy, made executable,
    with libtbb on LD_LIBRARY_PATH and what our FMUs need (host_environment)."""
    spec = importlib.util.find_spec("ecospy")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("ecospy is not installed (pip install -e '.[external]')")
    binaries = Path(list(spec.submodule_search_locations)[0]) / "binaries"
    exe = binaries / "ecos"
    if not exe.is_file():
        raise ImportError(f"no ecos executable in {binaries}")
    for tool in (exe, binaries / "proxyfmu"):
        if tool.is_file() and not os.access(tool, os.X_OK):
            tool.chmod(tool.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    env = host_environment()
    lib = tbb_library()
    if lib is not None:
        env["LD_LIBRARY_PATH"] = str(lib.parent)
    env["TMPDIR"] = str(ecos_tempdir())
    return [str(exe)], env


def run_ecos(args: List[str]) -> int:
    """`spacerobot ecos ARGS`: the `ecos` tool with ARGS in the environment it needs (this
    process's, plus ecos_command()'s); its exit status, and one line when it dies by a signal."""
    try:
        argv, env = ecos_command()
    except ImportError as exc:
        raise SystemExit(f"error: {exc}") from None
    rc = subprocess.run(argv + list(args), env=dict(os.environ, **env)).returncode
    if rc < 0:
        print(f"error: ecos died with signal {-rc}", file=sys.stderr)
        return 128 - rc
    return rc


def shell_assignments() -> str:
    """`spacerobot host-env`: the environment as `export NAME=value` lines."""
    env = host_environment()
    lines = [f"export {k}={v}" for k, v in env.items()]
    lib = tbb_library()
    if lib is not None:
        lines.append(f"export LD_LIBRARY_PATH={lib.parent}${{LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}}   # Ecos: libtbb")
    if libpython() is None:
        lines.append("# this Python is linked statically: a non-Python host cannot embed it")
    return "\n".join(lines)


def register(subparsers):
    p = subparsers.add_parser("host-env", help="the environment a non-Python host needs for the FMUs")
    p.set_defaults(func=lambda args: print(shell_assignments()))
    p = subparsers.add_parser("ecos", help="the ecos tool (ecospy) in the environment it needs: spacerobot ecos simulate ...",
                              add_help=False)
    p.add_argument("ecos_args", nargs=argparse.REMAINDER, help="passed to ecos unchanged")
    p.set_defaults(func=lambda args: sys.exit(run_ecos(args.ecos_args)))


def fmpy_parameter_set(ssp_path):
    """The SSP's parameter bindings as the one `parameter_set` fmpy 0.3.32's `simulate_ssp`
    accepts: a ParameterSet whose names are `component.variable`, with typed Python values (fmpy
    never reads the components' bindings itself, and applies the strings of an SSD's Booleans
    as True). See docs/hosts.md for what simulate_ssp still does differently."""
    spec = read_ssp(ssp_path)
    kinds = {bool: "Boolean", int: "Integer", float: "Real"}
    return ParameterSet(name=spec.name, parameters=[
        Parameter(name=f"{inst}.{var}", type=kinds[type(value)], value=value)
        for inst, values in spec.parameters.items() for var, value in values.items()])
