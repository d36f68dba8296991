"""Windows binaries of the native FMUs, cross-compiled with mingw-w64 (Debian package
gcc-mingw-w64-x86-64) from the very sources and flags of the Linux binary.

fmus/native_build.py compiles each model's Linux library with one command (`_compile_command`);
`windows_command` is that command with only what a PE DLL cannot take changed:

- the cross compiler instead of cc, the output `<id>.dll`;
- no -fPIC (meaningless for PE) and no linker version script (ELF only): a DLL exports what is
  marked dllexport, which fmi2Functions.h / fmi3Functions.h do for the FMI functions on _WIN32;
- added: -DSR_EXPORT= (the compiled kernels' entry points, dllexport on _WIN32 for ctypes,
  plant/kernel_common.h, stay internal: the DLL exports the FMI functions only, as the Linux
  library's version script makes it), -D__USE_MINGW_ANSI_STDIO=1 (mingw's C99 printf, so the
  messages format doubles as on Linux; msvcrt's does not follow C99 in every case),
  -static-libgcc (the DLL imports only Windows system libraries: KERNEL32 and msvcrt),
  -Wl,--no-insert-timestamp (the same bytes on every build: the FMU is written reproducibly).

-O2 -ffp-contract=off -fno-builtin-pow stay, so the arithmetic is the Linux binary's operation
for operation; libm is mingw-w64's (sin, exp, pow ...), which may differ from glibc's in the last
bit (tests/test_windows_binaries.py compares the outputs under Wine with the Linux build's).

The members: `binaries/win64/<id>.dll` (FMI 2.0) or `binaries/x86_64-windows/<id>.dll` (FMI 3.0):
`start` runs the cross compiler beside the Linux compilation (the two together take about as long
as one on two cores), `Pending.members()` waits for it; the DLL is kept in plant/native.py's cache
folder under a key of its sources, command and tool chain, and taken from there when the same FMU
is built again (the test modules each build the FMUs they test). Without the cross compiler, no
Windows binary, and one line on stderr per process saying so (`no_cross_note`; `members()` returns
[]). `key_members` is what the GUID, and so the build cache's key, must cover: the Windows command
and the cross tool chain's identity (the compiler's version line and a digest of the compiler
proper and of the static libraries linked in).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import weakref
import zipfile
from pathlib import Path
from typing import List, Optional

CROSS_CC = "x86_64-w64-mingw32-gcc"
ENV_CC = "SPACEROBOT_MINGW_CC"              # another cross compiler (name or path); "" or "none": none
PLATFORMS = {"2.0": "win64", "3.0": "x86_64-windows"}
DROPPED = ("-fPIC",)                        # and any -Wl,--version-script=
# --disable-auto-image-base: ld otherwise picks the image base from the output's path (a temporary
# folder), so two builds differed (the DLL is relocatable: Windows' ASLR moves it anyway)
ADDED = ("-DSR_EXPORT=", "-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc", "-Wl,--no-insert-timestamp",
         "-Wl,--disable-auto-image-base")
# what the compiler links into every DLL (their digests are part of the key)
_LINKED = ("cc1", "libgcc.a", "libmingwex.a", "libmsvcrt.a", "libm.a", "dllcrt2.o")
NO_WINDOWS = "the native FMUs carry no Windows binaries (binaries/win64, binaries/x86_64-windows)"

_said = False
_identity: dict = {}


def find_cross_compiler() -> Optional[str]:
    """$SPACEROBOT_MINGW_CC if set ("" or "none": no Windows binaries), else x86_64-w64-mingw32-gcc
    on PATH."""
    cc = os.environ.get(ENV_CC)
    if cc is not None:
        return None if cc.strip().lower() in ("", "none") else shutil.which(cc)
    return shutil.which(CROSS_CC)


def no_cross_note() -> str:
    """The one line the build prints without a cross compiler, saying why."""
    cc = os.environ.get(ENV_CC)
    if cc is None:
        why = f"no mingw-w64 cross compiler ({CROSS_CC}; Debian package gcc-mingw-w64-x86-64)"
    elif cc.strip().lower() in ("", "none"):
        why = f"{ENV_CC}={cc!r}"
    else:
        why = f"{ENV_CC}={cc!r} is not a program on PATH"
    return f"note: {why}: {NO_WINDOWS}"


def toolchain_identity(cc: str) -> str:
    """The cross compiler's version line and a digest of the compiler proper (cc1) and of the
    startup file and static libraries it links into a DLL: a new mingw-w64 or gcc package changes
    it (the version line alone, "12-win32", does not name the patch release)."""
    if cc not in _identity:
        def run(*args):
            try:
                return subprocess.run([cc, *args], capture_output=True, text=True, timeout=30).stdout.strip()
            except (OSError, subprocess.SubprocessError):
                return ""
        version = (run("--version").splitlines() or [cc])[0]
        h = hashlib.sha256()
        for name in _LINKED:
            found = run("-print-prog-name=cc1" if name == "cc1" else f"-print-file-name={name}")
            h.update(name.encode())
            if found and os.path.isfile(found):
                h.update(Path(found).read_bytes())
        _identity[cc] = f"{version} [{h.hexdigest()[:16]}]"
    return _identity[cc]


def windows_command(linux_cmd: List[str], cross_cc: str, out: str) -> List[str]:
    """The Linux compile command of fmus/native_build.py made a DLL's (see the module's text)."""
    cmd, args = [cross_cc], iter(linux_cmd[1:])
    for arg in args:
        if arg == "-o":
            next(args)
            cmd += ["-o", out]
        elif arg not in DROPPED and not arg.startswith("-Wl,--version-script"):
            cmd.append(arg)
    return cmd + list(ADDED)


def key_members(linux_cmd: List[str], cc: Optional[str] = None) -> list:
    """[(name, bytes, 0)] for the GUID's draft: the Windows command and tool chain; [] without a
    cross compiler (the FMU then has no Windows binary)."""
    cc = cc or find_cross_compiler()
    if cc is None:
        return []
    text = " ".join(windows_command(linux_cmd, "cc", "x")) + "\n" + toolchain_identity(cc)
    return [("toolchain-windows", text.encode(), 0)]


class Pending:
    """A Windows compilation under way (`start`); `members()` waits for it."""

    def __init__(self, proc: Optional[subprocess.Popen], cmd: List[str], out: Optional[Path], name: str,
                 cached: Optional[Path] = None):
        self.proc, self.cmd, self.out, self.name, self.cached = proc, cmd, out, name, cached
        # a Linux compilation that fails leaves this one unwaited: it is stopped, not left running
        self._stop = weakref.finalize(self, _stop, proc) if proc is not None else None

    def members(self) -> list:
        """[(binaries/<platform>/<id>.dll, bytes, deflated)], or [] without a cross compiler.
        Raises native_build.NativeBuildError when the compilation failed."""
        if self.proc is None:
            return [] if self.out is None else [(self.name, self.out.read_bytes(), zipfile.ZIP_DEFLATED)]
        try:
            _, err = self.proc.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        self._stop.detach()
        if self.proc.returncode != 0:
            from fmus.native_build import NativeBuildError
            raise NativeBuildError(f"{self.name}: {' '.join(self.cmd)} failed: {err.strip()[:2000]}")
        data = self.out.read_bytes()
        if self.cached is not None:
            _store(self.cached, data)
        return [(self.name, data, zipfile.ZIP_DEFLATED)]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.communicate()


def _cache_path(src: Path, cmd: List[str], out: Path, cc: str) -> Path:
    """Where the DLL of these sources, this command and this tool chain is kept (plant/native.py's
    cache folder): every file under `src` by its path, the command with its output left out, the
    tool chain's identity."""
    from plant import native
    h = hashlib.sha256()
    for path in sorted(p for p in Path(src).rglob("*") if p.is_file()):
        h.update(f"{path.relative_to(src).as_posix()}\0{path.stat().st_size}\0".encode())
        h.update(path.read_bytes())
    h.update(" ".join("OUT" if a == str(out) else a for a in cmd[1:]).encode())
    h.update(toolchain_identity(cc).encode())
    return native.cache_dir() / "windows" / f"{h.hexdigest()[:24]}.dll"


def _store(path: Path, data: bytes) -> None:
    """Atomically, and silently not where the cache folder cannot be written."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError:
        pass


def start(linux_cmd: List[str], src: Path, identifier: str, fmi_version: str = "2.0",
          cc: Optional[str] = None) -> Pending:
    """Start compiling binaries/<platform>/<identifier>.dll in `src` (the folder the Linux
    command runs in, whose parent holds the output) with `windows_command`, beside the Linux
    compilation; a DLL already compiled from the same sources with the same command and tool
    chain is taken from the cache folder instead (the tests build the same FMUs in several
    modules). Without a cross compiler, nothing and one line on stderr (once per process)."""
    global _said
    cc = cc or find_cross_compiler()
    name = f"binaries/{PLATFORMS[fmi_version]}/{identifier}.dll"
    if cc is None:
        if not _said:
            print(no_cross_note(), file=sys.stderr)
            _said = True
        return Pending(None, [], None, name)
    out = Path(src).parent / f"{identifier}.windows.dll"
    cmd = windows_command(linux_cmd, cc, str(out))
    cached = _cache_path(Path(src), cmd, out, cc)
    if cached.is_file():
        return Pending(None, cmd, cached, name)
    proc = subprocess.Popen(cmd, cwd=src, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    return Pending(proc, cmd, out, name, cached)


def binary_members(linux_cmd: List[str], src: Path, identifier: str, fmi_version: str = "2.0",
                   cc: Optional[str] = None) -> list:
    """`start(...).members()`: compile (or take from the cache) and wait."""
    return start(linux_cmd, src, identifier, fmi_version, cc).members()
