"""`run_sweep`: the points of a spec not already cached, evaluated on a Dask cluster (engine.py),
each finished point cached at once, then the outputs from the rows so far (also on Ctrl-C):
results.parquet and results.csv (one row per point: the design keys named as in the spec,
`sample`, `status`, `error`, `wall_s`, the metrics, `key`), summary.md and the plots."""
from __future__ import annotations

import contextlib
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import pandas as pd
from dask.base import tokenize

from .. import scenarios
from ..errors import SweepInterrupted
from ..runs import build
from . import engine
from .evaluation import empty_row, metric_columns
from .plots import write_plots
from .records import code_version, load_cached, make_task, save, ssp_version
from .spec import SweepSpec, design
from .summary import duration, write_summary

__all__ = ["SweepOutcome", "SweepInterrupted", "Progress", "resolve_ssp", "run_sweep"]


@dataclass
class SweepOutcome:
    """What `run_sweep` did: the table (pandas), where it is, the counts (points are rows;
    computed and reused count distinct points) and the files written."""

    table: pd.DataFrame
    out_dir: Path
    total: int
    computed: int
    reused: int
    failed: int
    engine_failed: int
    wall_s: float
    interrupted: bool = False
    cluster: str = ""
    versions: str = ""
    figures: List[Path] = field(default_factory=list)

    @property
    def done(self) -> int:
        return int(self.table["status"].isin(("ok", "failed")).sum())


class Progress:
    """Points done / failed / total, the rate and the ETA: one updating line on a terminal,
    a plain line every ~5 % or 30 s otherwise."""

    def __init__(self, total: int, reused: int, stream=None, enabled: bool = True):
        self.total, self.reused, self.done, self.failed, self.computed = total, reused, reused, 0, 0
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = self.last = time.perf_counter()
        self.step = max(1, (total - reused) // 20)

    def update(self, failed: bool) -> None:
        self.done += 1
        self.computed += 1
        self.failed += bool(failed)
        now = time.perf_counter()
        if self.enabled and (self.tty or self.computed % self.step == 0 or now - self.last > 30
                             or self.done == self.total):
            self.last = now
            self._print(now)

    def line(self, now: Optional[float] = None) -> str:
        el = (now or time.perf_counter()) - self.t0
        rate = self.computed / el * 60 if el > 0 else 0.0
        left = self.total - self.done
        eta = f", ETA {duration(left / rate * 60)}" if rate > 0 and left else ""
        return (f"sweep: {self.done}/{self.total} done ({self.failed} failed, {self.reused} reused), "
                f"{rate:.1f} points/min{eta}")

    def _print(self, now):
        if self.tty:
            self.stream.write("\r\033[K" + self.line(now) + ("\n" if self.done == self.total else ""))
        else:
            self.stream.write(self.line(now) + "\n")
        self.stream.flush()

    def close(self):
        if self.enabled and self.tty and self.done != self.total:
            self.stream.write("\n")
            self.stream.flush()


def resolve_ssp(spec: SweepSpec, build_dir: Path, build_fmus: bool) -> Optional[Path]:
    """The .ssp a co-simulation sweep runs (None for the other kinds).

    Parameters
    ----------
    spec : SweepSpec
        The checked spec.
    build_dir : Path
        The build folder: a shipped scenario's packed SSP is build_dir/ssp/<scenario>.ssp
        (build_dir/ssp/native/<scenario>.ssp with `fmus = "native"`).
    build_fmus : bool
        Build the FMUs and SSPs first (`spacerobot build`).

    Returns
    -------
    Path or None
        The spec's .ssp file, or the shipped scenario's; FileNotFoundError if it is not built.
    """
    if spec.kind != "cosimulation":
        return None
    if spec.ssp_path is not None:
        return spec.ssp_path
    if build_fmus:
        build(Path(build_dir), quiet=True)
    path = scenarios.ssp_folder(Path(build_dir) / "ssp", spec.fmus) / f"{spec.scenario}.ssp"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found (run `spacerobot build`, or sweep without --no-build)")
    return path


def run_sweep(spec: SweepSpec, out_dir, *, workers: Optional[int] = None, scheduler: Optional[str] = None,
              client=None, build_dir: Path = Path("build"), build_fmus: bool = True, progress: bool = True,
              plots: bool = True) -> SweepOutcome:
    """Evaluate every point of a spec not already cached, and write the outputs.

    Parameters
    ----------
    spec : SweepSpec
        The checked spec (`load_spec`).
    out_dir : str or Path
        The output folder; its points/ folder is the cache.
    workers, scheduler : optional
        The cluster, as `engine.connect` takes them, when no `client` is given.
    client : distributed.Client, optional
        A client from `engine.connect` (its workers prepared by our plugins).
    build_dir : Path
        Where the FMUs and SSPs of a co-simulation are (`resolve_ssp`).
    build_fmus : bool
        Build them first.
    progress : bool
        Progress lines on stderr.
    plots : bool
        Write the figures.

    Returns
    -------
    SweepOutcome
        The table and the counts. On Ctrl-C the finished points are kept, the outputs written
        and SweepInterrupted raised (its `outcome`).
    """
    out_dir = Path(out_dir)
    cache = out_dir / "points"
    cache.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    ssp_file = resolve_ssp(spec, build_dir, build_fmus)
    ssp = ssp_file.read_bytes() if ssp_file is not None else None
    fmu, token = (ssp_version(ssp), tokenize(ssp)) if ssp is not None else (None, None)
    points, code = design(spec), code_version()
    tasks = [make_task(spec, p, code, fmu, token) for p in points]
    distinct = list({t["key"]: t for t in tasks}.values())
    rows: Dict[str, dict] = {t["key"]: r for t in distinct if (r := load_cached(cache, t["key"])) is not None}
    todo = [t for t in distinct if t["key"] not in rows]
    reused = len(rows)
    bar = Progress(len(distinct), reused, enabled=progress)
    lost: Dict[str, dict] = {}
    interrupted, cluster = False, ""

    def finished(task: dict, row: dict, engine_lost: bool) -> None:
        if engine_lost:
            lost[task["key"]] = row
        else:
            save(cache, task["key"], task, row)
            rows[task["key"]] = row
        bar.update(row["status"] != "ok")

    if todo:
        if progress:
            print(f"sweep {spec.name}: {len(tasks)} points ({reused} cached), {spec.kind} of {spec.scenario}",
                  file=sys.stderr, flush=True)
        with (contextlib.nullcontext(client) if client is not None else engine.connect(workers, scheduler)) as c:
            cluster = engine.cluster_text(c)
            if progress:
                print(f"cluster {cluster}", file=sys.stderr, flush=True)
            interrupted = engine.compute(c, todo, ssp, token, finished)
    bar.close()
    table = results_table(spec, tasks, points, rows, lost)
    table.to_parquet(out_dir / "results.parquet", index=False)
    table.to_csv(out_dir / "results.csv", index=False)
    outcome = SweepOutcome(table, out_dir, len(tasks), len(rows) - reused, reused,
                           int((table["status"] == "failed").sum()), len(lost), time.perf_counter() - t_start,
                           interrupted, cluster, f"code {tasks[0]['code']}" + (f", FMUs {fmu}" if fmu else ""))
    outcome.figures = write_plots(spec, table, out_dir) if plots else []
    write_summary(spec, outcome)
    if interrupted:
        raise SweepInterrupted(outcome)
    return outcome


def results_table(spec: SweepSpec, tasks, points, rows: Dict[str, dict], lost: Dict[str, dict]) -> pd.DataFrame:
    """One row per point (design order): its design values, `sample`, status, error, wall_s, the
    metrics and its key; a point neither finished nor lost is "not run"."""
    records = []
    for t, p in zip(tasks, points):
        row = rows.get(t["key"]) or lost.get(t["key"]) or empty_row(spec.kind, "not run", "interrupted")
        rec = {k: p.values[k] for k in spec.columns}
        if spec.random:
            rec["sample"] = p.sample
        rec.update(status=row["status"], error=row["error"], wall_s=row["wall_s"])
        rec.update({c: row.get(c, math.nan) for c in metric_columns(spec.kind)})
        rec["key"] = t["key"]
        records.append(rec)
    return pd.DataFrame.from_records(records)
