"""Versions, keys and the cache of finished points: the code version (`code_version`, the sources
that decide a point's result, the evaluation module among them as a file), the FMUs' version
(`ssp_version`), a point's task and cache key (`make_task`), and OUT/points/<key>.json
(`load_cached`, `save`).

The cache key is a SHA-256 of the task as JSON, not a Dask token: it names files that outlive
a run, so it must not change with the Dask version."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Dict, List, Optional

from ..provenance import REPO, archive_digest, files_digest, source_files
from ..runs import write_atomic
from .spec import Point, SweepSpec

__all__ = ["code_files", "code_version", "worker_code_version", "ssp_version", "make_task", "load_cached",
           "save"]

# Modules that cannot change a point's result: the command line, figures, external hosts, and of
# this package everything but the evaluation module (the client's spec, engine, tables, summary).
_PRESENTATION = ("orchestrator/cli.py", "orchestrator/plots.py", "orchestrator/hosts.py")
_SWEEPS, _EVALUATION = "orchestrator/sweeps/", "orchestrator/sweeps/evaluation.py"
_worker_code: Dict[str, str] = {}
# An SSP's version: a digest of its content (every member, the FMUs' members recursively, zip
# timestamps aside).
ssp_version = archive_digest


def _client_only(rel: str) -> bool:
    return rel in _PRESENTATION or (rel.startswith(_SWEEPS) and rel != _EVALUATION)


def code_files() -> List[str]:
    """The sources of the code version, relative to the repository: the code files of plant/,
    controllers/, fmus/, orchestrator/ (provenance.py `source_files`) but the presentation modules."""
    return [p.relative_to(REPO).as_posix() for p in source_files(skip=_client_only)]


def code_version() -> str:
    """A digest of `code_files` as they are on disk now (a dirty tree counts): 16 hex digits."""
    return files_digest(source_files(skip=_client_only))[:16]


def worker_code_version() -> str:
    """The code version of this process, taken at its first point (when the evaluation imports
    the models): a worker keeps the code it imported, whatever changes on disk later."""
    if "v" not in _worker_code:
        _worker_code["v"] = code_version()
    return _worker_code["v"]


def make_task(spec: SweepSpec, point: Point, code: str, fmu: Optional[str], ssp_token: Optional[str]) -> dict:
    """The worker's task for a point: plain data, and its cache key.

    Parameters
    ----------
    spec : SweepSpec
        The checked spec.
    point : Point
        One of `design(spec)`.
    code : str
        The client's code version (`code_version`).
    fmu : str or None
        The FMUs' version (`ssp_version`) of a co-simulation.
    ssp_token : str or None
        The Dask token of the SSP bytes (which copy a worker holds; not in the key).

    Returns
    -------
    dict
        kind, scenario (None for an .ssp), overrides (typed: [instance, variable, value], [set]
        then the point's), step, algorithm, stop_time, window, output_interval, fmu, key
        (20 hex digits of the SHA-256 of all those and the code version), code, ssp_token.
    """
    overrides, step, algorithm = [], spec.step, spec.algorithm
    for key, v in {**spec.fixed, **point.values}.items():
        if key == "step":
            step = float(v)
        elif key == "algorithm":
            algorithm = v
        else:
            overrides.append([*key.split(".", 1), v])
    task = {"kind": spec.kind, "scenario": spec.scenario if spec.ssp_path is None else None, "overrides": overrides,
            "step": step, "algorithm": algorithm, "stop_time": spec.stop_time,
            "window": list(spec.window) if spec.window else None, "output_interval": spec.output_interval, "fmu": fmu}
    task["key"] = hashlib.sha256(json.dumps({**task, "code": code}, sort_keys=True).encode()).hexdigest()[:20]
    task.update(code=code, ssp_token=ssp_token)
    return task


def load_cached(cache: Path, key: str) -> Optional[dict]:
    """The row of a finished point in the cache folder, or None (absent, torn or foreign)."""
    p = cache / f"{key}.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())["row"]
    except (ValueError, KeyError, OSError):      # a torn or foreign file: compute the point again
        return None


def save(cache: Path, key: str, task: dict, row: dict) -> None:
    """Write a finished point to the cache folder atomically (runs.py `write_atomic`; its task
    without the SSP token)."""
    text = json.dumps({"key": key, "task": {k: v for k, v in task.items() if k != "ssp_token"}, "row": row},
                      default=str)
    write_atomic(cache / f"{key}.json", lambda f: f.write(text))
