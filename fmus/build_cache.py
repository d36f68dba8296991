"""Reproducible archives and the build cache's bookkeeping.

Reproducible: `write_zip` writes members in the order given, each with the same timestamp
(`SOURCE_DATE_EPOCH` when set, else 1980-01-01 00:00:00, the earliest a zip can hold), the
same permissions (0644; 0755 under binaries/) and the Unix "made by" field, so the same
members give the same bytes on any machine with the same zlib. fmus/build.py writes the FMUs
with it, orchestrator/ssp.py the SSPs, orchestrator/runs.py the FMUs after the validation
references are appended.

Cache: `digest` hashes what a built file depends on (file contents, versions, options) into a
key; `Manifest` (`manifest.json` beside the built files) records each file's key and the
sha256 of the bytes written, so a file is reused only when its key is unchanged and it is
still the file that was written (a file replaced, edited or half-written is rebuilt).
"""
from __future__ import annotations

import hashlib
import json
import os
import time
import zipfile
from pathlib import Path
from typing import Dict, Iterable, Sequence, Tuple

MANIFEST = "manifest.json"
_FORMAT = 1


def zip_date_time() -> Tuple[int, int, int, int, int, int]:
    """The timestamp of every member: SOURCE_DATE_EPOCH (UTC, clamped to 1980) or 1980-01-01."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch:
        try:
            t = time.gmtime(int(epoch))
        except ValueError:
            raise SystemExit(f"error: SOURCE_DATE_EPOCH={epoch!r} is not an integer number of seconds") from None
        if t.tm_year >= 1980:
            return tuple(t[:6])
    return (1980, 1, 1, 0, 0, 0)


def member_info(name: str, compress_type: int = zipfile.ZIP_DEFLATED) -> zipfile.ZipInfo:
    """A ZipInfo with the fixed timestamp, permissions and system."""
    info = zipfile.ZipInfo(name, date_time=zip_date_time())
    info.compress_type = compress_type
    info.create_system = 3                                   # Unix
    mode = 0o755 if name.startswith("binaries/") else 0o644
    info.external_attr = (0o100000 | mode) << 16             # regular file
    return info


def read_members(path: Path) -> list:
    """[(name, bytes, compress_type)] of a zip, in its order (directory entries dropped)."""
    with zipfile.ZipFile(path) as zf:
        return [(i.filename, zf.read(i), i.compress_type) for i in zf.infolist() if not i.is_dir()]


def write_zip(path: Path, members: Iterable[Tuple[str, bytes, int]]) -> Path:
    """Write members (name, bytes, compress type) in this order, reproducibly, atomically."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with zipfile.ZipFile(tmp, "w") as zf:
            for name, data, compress in members:
                zf.writestr(member_info(name, compress), data)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def digest(*parts) -> str:
    """A key from JSON-able parts (dicts sorted) and files (Path: name and content)."""
    h = hashlib.sha256()
    for part in parts:
        if isinstance(part, Path):
            h.update(b"file\0" + part.name.encode() + b"\0" + hashlib.sha256(part.read_bytes()).digest())
        else:
            h.update(json.dumps(part, sort_keys=True, default=str).encode() + b"\0")
    return h.hexdigest()[:32]


def files_digest(root: Path, files: Sequence[Path]) -> str:
    """A key over files named relative to root (so that two checkouts give the same key)."""
    h, root = hashlib.sha256(), Path(root).resolve()
    for f in sorted(Path(f).resolve() for f in files):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + hashlib.sha256(Path(f).read_bytes()).digest())
    return h.hexdigest()[:32]


class Manifest:
    """`manifest.json` in a build folder: file name -> {"key", "sha256", ...}."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / MANIFEST
        try:
            raw = json.loads(self.path.read_text())
            self.entries: Dict[str, dict] = raw["files"] if raw.get("format") == _FORMAT else {}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            self.entries = {}

    def fresh(self, name: str, key: str) -> bool:
        """The file `name` beside the manifest was written for `key` and is unchanged since."""
        entry = self.entries.get(name)
        path = self.path.parent / name
        return bool(entry) and entry.get("key") == key and path.is_file() and entry.get("sha256") == file_sha256(path)

    def record(self, name: str, key: str, **extra) -> None:
        self.entries[name] = {"key": key, "sha256": file_sha256(self.path.parent / name), **extra}

    def forget(self) -> None:
        """Drop the manifest (before a rebuild: an interrupted build then leaves nothing trusted)."""
        self.entries = {}
        if self.path.exists():
            self.path.unlink()

    def save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"format": _FORMAT, "files": self.entries}, indent=1, sort_keys=True) + "\n")
        os.replace(tmp, self.path)

    def why_stale(self, keys: Dict[str, str], inputs: Dict[str, str], shared: str = "shared inputs changed") -> str:
        """Why the files of `keys` (name -> key) are not all fresh, in a few words; `inputs`
        (name -> the key of the file's own inputs, recorded as "inputs") tells which changed."""
        if not self.entries:
            return "nothing built here yet" if not self.path.exists() else "no usable manifest"
        changed = [n for n in keys if self.entries.get(n, {}).get("inputs") != inputs.get(n)]
        if changed:
            return "inputs changed: " + ", ".join(Path(n).stem for n in changed)
        missing = [n for n in keys if not (self.path.parent / n).is_file()]
        if missing:
            return "missing: " + ", ".join(missing)
        altered = [n for n in keys if self.entries.get(n, {}).get("sha256") != file_sha256(self.path.parent / n)]
        if altered:
            return "changed since built: " + ", ".join(altered)
        return shared
