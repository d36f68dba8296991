"""What made a result: versions, and digests of the code and of FMUs and SSPs.

    REPO                    the checkout (the folder holding plant/, controllers/, fmus/, orchestrator/)
    versions()              Python, numpy, scipy, fmpy, pythonfmu, spacerobot-fmi and the git commit
                            (what `spacerobot run` records in its JSON)
    library_versions()      the same without the git commit: what the FMUs' references record
                            (an FMU's bytes depend on its content alone, never on the commit)
    files_digest(files)     a digest of files named relative to REPO (fmus/build_cache.py)
    source_files(...)       the code files of the packages (.py, .c, .h, .ssd), for a code digest
    reference_sources()     the modules that make the references the build appends to every FMU
    archive_digest(data)    a digest of a zip's members (FMUs inside recursively), timestamps aside
"""
from __future__ import annotations

import hashlib
import io
import platform
import subprocess
import zipfile
from importlib.metadata import version
from pathlib import Path
from typing import Callable, Iterable, List, Optional, Sequence

import fmpy
import numpy as np
import scipy

from fmus.build_cache import files_digest as _files_digest

__all__ = ["REPO", "versions", "library_versions", "files_digest", "source_files", "REFERENCE_MODULES",
           "reference_sources", "archive_digest"]

REPO = Path(__file__).resolve().parent.parent
CODE_PACKAGES = ("plant", "controllers", "fmus", "orchestrator")
CODE_SUFFIXES = (".py", ".c", ".h", ".ssd")

# What the FMUs' validation references depend on beyond the FMUs themselves: the modules that
# record the closed loop, drive the FMUs and write the files (orchestrator/validation/, every
# module of it), as names under orchestrator.
_VALIDATION = REPO / "orchestrator" / "validation"
REFERENCE_MODULES = ("__init__", "errors", "master", "interrupts", "session", "fmu", "results", "provenance", "loop",
                     "scenarios", "system", "overrides", "ssp", "runs") \
    + tuple("validation" + ("" if p.stem == "__init__" else f".{p.stem}") for p in sorted(_VALIDATION.glob("*.py")))


def versions() -> dict:
    out = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
           "fmpy": fmpy.__version__}
    try:
        out["pythonfmu"] = version("pythonfmu")
        out["spacerobot-fmi"] = version("spacerobot-fmi")
    except Exception as exc:      # not installed as a distribution (running from a checkout)
        out["distribution"] = f"unknown ({type(exc).__name__})"
    try:
        out["git"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                                    text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError) as exc:
        out["git"] = f"unknown ({type(exc).__name__})"
    return out


def library_versions() -> dict:
    """What made the references: the versions of Python and the libraries (`versions`) without
    the git commit; `attach_references` adds the five FMUs' GUIDs, which are digests of their
    content (fmus/build.py `content_guid`). Never the commit or the state of the checkout: an
    FMU's bytes depend on its content alone (the same sources give the same FMU in any clone, at
    any commit; the build cache and the sweep's point cache rely on it)."""
    return {k: v for k, v in versions().items() if k != "git"}


def files_digest(files: Iterable[Path], root: Path = REPO) -> str:
    """A digest of `files` named relative to `root` (so that two checkouts give the same one)."""
    return _files_digest(root, list(files))


def source_files(skip: Optional[Callable[[str], bool]] = None, packages: Sequence[str] = CODE_PACKAGES,
                 suffixes: Sequence[str] = CODE_SUFFIXES) -> List[Path]:
    """The code files of `packages` under REPO as they are on disk (a dirty tree counts), package
    by package, each sorted, except those whose path relative to REPO `skip` is true for."""
    return [p for pkg in packages for p in sorted((REPO / pkg).rglob("*"))
            if p.suffix in suffixes and "__pycache__" not in p.parts
            and not (skip is not None and skip(p.relative_to(REPO).as_posix()))]


def reference_sources() -> List[Path]:
    """The files that make the FMUs' references: the `REFERENCE_MODULES` and the readme template."""
    modules = [REPO / "orchestrator" / (m.replace(".", "/") + ".py") for m in REFERENCE_MODULES]
    return [p if p.is_file() else p.with_suffix("") / "__init__.py" for p in modules] \
        + [_VALIDATION / "readme_template.md"]


def archive_digest(data: bytes) -> str:
    """A digest of a zip archive's content (an SSP, an FMU): every member as it is, members that
    are FMUs recursively, zip timestamps aside (a build is reproducible, fmus/build.py: a rebuild
    of the same sources gives the same bytes, GUID included)."""
    h = hashlib.sha256()

    def visit(blob: bytes):
        with zipfile.ZipFile(io.BytesIO(blob)) as zf:
            for name in sorted(zf.namelist()):
                content = zf.read(name)
                h.update(name.encode() + b"\0")
                if name.endswith(".fmu"):
                    visit(content)
                else:
                    h.update(content)
    visit(data)
    return h.hexdigest()[:16]
