"""Build our FMUs from the sources, reproducibly.

Each FMU is self-contained: it bundles the pure model code it needs under a package name
unique to that FMU (`srfmu_<modelname>`), because pythonfmu runs every FMU of a process in one
interpreter with one `sys.modules`: two FMUs that both bundled a top-level `plant` would share
(and could silently mix) one copy. The bundled sources are ours with their `from plant ...`,
`from controllers ...` and `from fmus ...` imports rewritten to the unique package.

pythonfmu finds the slave class in the launcher script by the regex
`^class (\\w+)\\(\\s*Fmi2Slave\\s*\\)`, so the generated launcher binds our class to that name.

Compiled kernels (plant/kernel.c, controllers/kernel.c) are compiled here with the C compiler
found on the machine (plant/native.py: $CC, cc, gcc or clang) and travel inside the FMU next to
the bundled package that loads them, with `native_build.json` saying what was built. Without a
compiler the build says so in one line and the FMUs carry the numpy path only (their
`compiled_kernels` parameter then starts false).

Reproducible (`make_reproducible`): the same sources, compiler and options give the same bytes.
pythonfmu writes a random GUID (uuid1), the generation time and the zip members in directory
order with their file times; we rewrite the FMU with the members sorted, fixed timestamps and
permissions (fmus/build_cache.py), no generationDateAndTime (optional in FMI 2.0; the time of
SOURCE_DATE_EPOCH when that is set) and a GUID derived from the content: a hash of every
member (bundled sources, compiled kernels, native_build.json with compiler and flags, the
model description with its interface) with the GUID left out. gcc's output does not depend on
the folder it builds in (no -g; the symbol table holds the source's base name only).

`input_key` is what an FMU depends on, for the build cache (orchestrator/runs.py `build`): the
files it bundles, the kernels' sources and headers, the compiler and flags, the options, this
builder, pythonfmu's files and the versions that shape the model description.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional

from fmus import build_cache
from fmus.pythonfmu_compat import LAUNCHER_GUARD
from fmus.registry import BUNDLED_PACKAGES, BY_MODEL, FmuEntry

REPO = Path(__file__).resolve().parent.parent
DEFAULT_OUT = REPO / "build" / "fmus"
_IMPORT_FROM = re.compile(r"^(\s*)from\s+(plant|controllers|fmus)(\.|\s)", re.MULTILINE)
_IMPORT_PLAIN = re.compile(r"^\s*import\s+(plant|controllers|fmus)\b", re.MULTILINE)


# The base class and its helpers, bundled into every FMU.
FMU_SUPPORT = ("base", "fmu_state", "model_description", "pythonfmu_compat")


# model name -> its entry in the registry of our FMUs (fmus/registry.py): module, class, the
# packages it bundles and the kernels it uses.
FmuSpec = FmuEntry
FMUS: Dict[str, FmuSpec] = dict(BY_MODEL)


def kernel_sources() -> Dict[str, tuple]:
    """package -> (library stem, C source) of each compiled kernel."""
    from controllers import compiled as controllers_compiled
    from plant import compiled as plant_compiled
    return {"plant": (plant_compiled.STEM, plant_compiled.SOURCE),
            "controllers": (controllers_compiled.STEM, controllers_compiled.SOURCE)}


@dataclass
class Kernels:
    """The kernels compiled once for a build: package -> library path, or why there is none."""

    libraries: Dict[str, Path]
    compiler: Optional[str]
    reason: Optional[str]

    @classmethod
    def compile(cls, folder: Path, use_compiler: bool = True) -> "Kernels":
        from plant import native
        if not use_compiler:
            return cls({}, None, "built without compiled kernels (--no-compile)")
        libs, compiler = {}, None
        try:
            for package, (stem, source) in kernel_sources().items():
                out = Path(folder) / native.library_name(stem)
                compiler = native.compile_library(source, out)
                libs[package] = out
        except native.CompilerError as exc:
            return cls({}, None, str(exc))
        return cls(libs, compiler, None)

    def install(self, spec: FmuSpec, root: Path) -> None:
        """Put each kernel the FMU uses, and the record native.py reads, next to its package."""
        from plant import native
        for package, (stem, _) in kernel_sources().items():
            if package not in spec.packages:
                continue
            folder = root / package
            if package in spec.kernels and package in self.libraries:
                shutil.copy2(self.libraries[package], folder / self.libraries[package].name)
                native.write_build_info(folder, stem, self.compiler, None)
            else:
                why = self.reason if package in spec.kernels else f"not used by {spec.model_name}"
                native.write_build_info(folder, stem, None, why)




def rewrite_imports(source: str, package: str, origin: str = "") -> str:
    """Point our absolute imports at the FMU's unique package."""
    plain = _IMPORT_PLAIN.search(source)
    if plain:
        raise ValueError(f"{origin}: use 'from {plain.group(1)} import ...' (plain 'import {plain.group(1)}' "
                         "cannot be bundled)")
    return _IMPORT_FROM.sub(lambda m: f"{m.group(1)}from {package}.{m.group(2)}{m.group(3)}", source)


def package_files(src: Path) -> List[Path]:
    """The files of a package that an FMU bundles (C sources and headers: for the record)."""
    return [path for path in sorted(src.rglob("*.py")) + sorted(src.rglob("*.c")) + sorted(src.rglob("*.h"))
            if "__pycache__" not in path.parts]


def support_files(spec: FmuSpec, repo: Path = REPO) -> List[Path]:
    """The modules of fmus/ that an FMU bundles."""
    return [repo / "fmus" / f"{module}.py" for module in FMU_SUPPORT + (spec.module,)]


def _copy_package(src: Path, dst: Path, package: str):
    for path in package_files(src):
        target = dst / path.relative_to(src)
        target.parent.mkdir(parents=True, exist_ok=True)
        text = path.read_text()
        target.write_text(rewrite_imports(text, package, str(path)) if path.suffix == ".py" else text)


def stage(spec: FmuSpec, staging: Path, kernels: Optional[Kernels] = None) -> Path:
    """Write the launcher script and the bundled package (with its compiled kernels); return
    the launcher path."""
    package = f"srfmu_{spec.model_name.lower()}"
    root = staging / package
    root.mkdir(parents=True)
    (root / "__init__.py").write_text(f'"""Model code bundled into the {spec.model_name} FMU."""\n')
    for name in spec.packages:
        if (REPO / name).is_dir():
            _copy_package(REPO / name, root / name, package)
    fmus_dir = root / "fmus"
    fmus_dir.mkdir()
    (fmus_dir / "__init__.py").write_text("")
    for src in support_files(spec):
        (fmus_dir / src.name).write_text(rewrite_imports(src.read_text(), package, str(src)))
    (kernels or Kernels({}, None, "built without compiled kernels")).install(spec, root)
    launcher = staging / f"{spec.model_name}.py"
    launcher.write_text(
        f'"""Launcher of the {spec.model_name} FMU (generated by fmus/build.py)."""\n'
        f"import ctypes as _ctypes\n"
        f"from {package}.fmus.{spec.module} import {spec.class_name} as Fmi2Slave\n\n\n"
        f"class {spec.model_name}(Fmi2Slave):\n    pass\n\n\n"
        + LAUNCHER_GUARD
    )
    return launcher


def toolchain(compile_kernels: bool = True) -> dict:
    """What compiles the kernels (or that nothing does), as it goes into an FMU's input key."""
    from plant import native
    if not compile_kernels:
        return {"compile": False}
    cc = native.find_compiler()
    return {"compile": True, "cc": cc, "version": native.compiler_version(cc) if cc else None,
            "CC": os.environ.get("CC"), "cflags": list(native.CFLAGS), "libs": list(native.LIBS),
            "platform": native.platform_tag()}


def _pythonfmu_files() -> List[Path]:
    import pythonfmu
    here = Path(pythonfmu.__file__).parent
    return sorted(here.glob("*.py")) + sorted(p for p in (here / "resources" / "binaries").rglob("*") if p.is_file())


def input_key(spec: FmuSpec, tools: dict, repo: Path = REPO) -> str:
    """A hash of everything the FMU of `spec` is made from (files named relative to `repo`, so
    two checkouts of the same sources give the same key). `tools` is `toolchain(...)`."""
    from importlib.metadata import version
    import zlib
    from plant import native
    files = [f for name in spec.packages if (repo / name).is_dir() for f in package_files(repo / name)]
    files += support_files(spec, repo) + [repo / "fmus" / f for f in ("build.py", "build_cache.py", "registry.py")]
    for package in spec.kernels:                 # the kernels it compiles, with the headers they include
        source = repo / package / "kernel.c"
        files += [source] + [h for h in native.local_includes(source) if h.is_file()]
    return build_cache.digest(
        {"spec": [spec.model_name, spec.module, spec.class_name, list(spec.packages), list(spec.kernels)],
         "tools": tools, "python": sys.version, "numpy": version("numpy"), "scipy": version("scipy"),
         "pythonfmu": version("pythonfmu"), "zlib": zlib.ZLIB_RUNTIME_VERSION,
         "SOURCE_DATE_EPOCH": os.environ.get("SOURCE_DATE_EPOCH")},
        build_cache.files_digest(repo, sorted(set(f.resolve() for f in files))),
        build_cache.files_digest(_pythonfmu_files()[0].parent, _pythonfmu_files()))


_GUID = re.compile(rb'(<fmiModelDescription\b[^>]*?\sguid=")([^"]*)(")', re.S)
_GENERATED = re.compile(rb'\sgenerationDateAndTime="[^"]*"')


def content_guid(members) -> str:
    """The GUID of an FMU with these members: a hash of every name and content, the model
    description's GUID and generation time left out, shaped as a name-based UUID."""
    import uuid
    h = hashlib.sha256()
    for name, data, _ in members:
        if name == "modelDescription.xml":
            data = _GENERATED.sub(b"", _GUID.sub(rb"\g<1>\g<3>", data, count=1))
        h.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
    return str(uuid.UUID(bytes=h.digest()[:16], version=5))


def make_reproducible(path: Path) -> str:
    """Rewrite the FMU pythonfmu built: members sorted, fixed timestamps and permissions, no
    generation time (SOURCE_DATE_EPOCH's if set), the content-derived GUID. Returns the GUID."""
    members = sorted(build_cache.read_members(path))
    if sum(name == "modelDescription.xml" for name, _, _ in members) != 1:
        raise SystemExit(f"{path}: expected one modelDescription.xml")
    guid = content_guid(members)
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    stamp = (b' generationDateAndTime="' + "{:04d}-{:02d}-{:02d}T{:02d}:{:02d}:{:02d}Z".format(
        *build_cache.zip_date_time()).encode() + b'"') if epoch else b""
    out = []
    for name, data, compress in members:
        if name == "modelDescription.xml":
            data, n = _GUID.subn(rb"\g<1>" + guid.encode() + rb"\g<3>", data, count=1)
            if n != 1:
                raise SystemExit(f"{path}: no guid in modelDescription.xml")
            data = _GENERATED.sub(stamp, data, count=1)
        out.append((name, data, compress))
    build_cache.write_zip(path, out)
    return guid


def build_fmu(spec: FmuSpec, out_dir: Path = DEFAULT_OUT, kernels: Optional[Kernels] = None) -> Path:
    from pythonfmu.builder import FmuBuilder

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"build_{spec.model_name}_") as tmp:
        staging = Path(tmp)
        launcher = stage(spec, staging, kernels)
        package_dir = staging / f"srfmu_{spec.model_name.lower()}"
        target = out_dir / f"{spec.model_name}.fmu"
        if target.exists():
            target.unlink()
        path = FmuBuilder.build_FMU(launcher, dest=out_dir, project_files=[package_dir],
                                    canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        make_reproducible(Path(path))
        # The staged modules must not linger in this process: the next build or a test may
        # load the same FMU from its .fmu through the C wrapper.
        for name in list(sys.modules):
            if name == spec.model_name or name.startswith(f"srfmu_{spec.model_name.lower()}"):
                del sys.modules[name]
        if str(staging) in sys.path:
            sys.path.remove(str(staging))
    return Path(path)


def build_all(names: Optional[List[str]] = None, out_dir: Path = DEFAULT_OUT, validate: bool = True,
              quiet: bool = False, compile_kernels: bool = True) -> Dict[str, Path]:
    """Build the named FMUs (default: all whose module exists), with compiled kernels unless
    `compile_kernels` is false or there is no C compiler, and validate them with fmpy."""
    names = names or [n for n, s in FMUS.items() if (REPO / "fmus" / f"{s.module}.py").exists()]
    for name in names:
        if name not in FMUS:
            raise SystemExit(f"unknown FMU {name!r}; known: {', '.join(FMUS)}")
    built = {}
    with tempfile.TemporaryDirectory(prefix="build_kernels_") as tmp:
        kernels = Kernels.compile(Path(tmp), compile_kernels)
        if kernels.reason and compile_kernels:
            print(f"note: FMUs built without compiled kernels, they use the numpy path: {kernels.reason}",
                  file=sys.stderr)
        for name in names:
            built[name] = _build_and_validate(FMUS[name], out_dir, kernels, validate, quiet)
    return built


def _build_and_validate(spec: FmuSpec, out_dir: Path, kernels: Kernels, validate: bool, quiet: bool) -> Path:
    path = build_fmu(spec, out_dir, kernels)
    if validate:
        from fmpy.validation import validate_fmu
        problems = validate_fmu(str(path))
        if problems:
            raise SystemExit(f"{path.name} does not validate:\n  " + "\n  ".join(problems))
    if not quiet:
        print(f"built {path}")
    return path


def main(argv=None):
    parser = argparse.ArgumentParser(description="Build the FMUs from the sources.")
    parser.add_argument("names", nargs="*", help=f"FMUs to build (default all): {', '.join(FMUS)}")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder")
    parser.add_argument("--no-compile", action="store_true", help="numpy path only (no compiled kernels)")
    args = parser.parse_args(argv)
    build_all(args.names or None, args.out, compile_kernels=not args.no_compile)


if __name__ == "__main__":
    main()
