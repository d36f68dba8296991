"""The figures of a sweep (`write_plots`), as its design allows: a metric against a 1-D sweep,
heat maps for a 2-D grid, histograms and scatter plots for Monte Carlo, DSC-wAFA against
DSC-woAFA point by point."""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import List

import matplotlib
import matplotlib.ticker
import numpy as np
from matplotlib.colors import LogNorm

from ..metrics import COORDS
from ..plots import save_figure
from ..report import PAPER
from .spec import SweepSpec
from .summary import fmt, groups, main_metrics, numeric_axes, pairs, paper_comparison, stable_step_cells, step_text

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)

__all__ = ["write_plots"]

def write_plots(spec: SweepSpec, table, out_dir: Path) -> List[Path]:
    """The figures the design allows (module docstring), into `out_dir`.

    Parameters
    ----------
    spec : SweepSpec
        The spec that was run.
    table : pandas.DataFrame
        Its results table (run.py `results_table`); only the ok rows are drawn.
    out_dir : Path
        Where the PNG files go.

    Returns
    -------
    list of Path
        The files written: line_<key>.png (a 1-D sweep, groups overlaid: DSC-wAFA and DSC-woAFA,
        algorithms), heatmap_<metric>.png (a 2-D grid), histograms.png and scatter_<metric>.png
        (Monte Carlo), wafa_vs_woafa.png (both controllers).
    """
    ok = table[table["status"] == "ok"]
    if not len(ok):
        return []
    axes = numeric_axes(spec, ok)
    metrics = main_metrics(spec.kind)
    files = []
    if not spec.random and len(axes) == 1:
        files.append(_plot_lines(spec, ok, axes[0], metrics, out_dir / f"line_{_slug(axes[0])}.png"))
    if not spec.random and len(axes) == 2:
        for m in metrics:
            files.append(_plot_heatmaps(spec, ok, axes, m, out_dir / f"heatmap_{m}.png"))
    if spec.random:
        files.append(_plot_histograms(spec, ok, metrics, out_dir / "histograms.png"))
        for m in metrics:
            files.append(_plot_scatter(spec, ok, m, out_dir / f"scatter_{m}.png"))
    if spec.kind != "stable-step" and paper_comparison(ok, spec.columns) is not None:
        files.append(_plot_pairs(pairs(ok, spec.columns), out_dir / "wafa_vs_woafa.png"))
    return files


def _slug(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", key).strip("_")


def _metric_label(m: str) -> str:
    if m == "stable_step":
        return "largest stable step (s)"
    return f"max |e_{m[-1]}| over window (rad)" if m.startswith("e_max_") else m


def _paper_lines(line, m: str, **style) -> None:
    """The paper's max |e| of both controllers as lines (`line`: ax.axhline or ax.axvline) on a
    max |e| metric's axis."""
    if m.startswith("e_max_"):
        i = COORDS.index(m[len("e_max_"):])
        for v, ls in (("wAFA", ":"), ("woAFA", "--")):
            line(PAPER["e_max"][v][i], ls=ls, label=f"paper DSC-{v}", **style)


def _figure(n: int, width: float, height: float, cols: int = 0):
    """(figure, axes) of n panels of width x height inches, `cols` (default all) to a row."""
    cols = cols or n
    rows = math.ceil(n / cols)
    return plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)


def _finish(fig, axs, title: str, path: Path, legend: float = 7, fontsize: float = 9) -> Path:
    """The first panel's legend (unless `legend` is 0), the title, the file."""
    if legend:
        axs[0][0].legend(fontsize=legend)
    fig.suptitle(title, fontsize=fontsize)
    return save_figure(fig, path)


def _log_ok(values) -> bool:
    """Positive values spanning some range: a log axis."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return v.size > 0 and bool(np.all(v > 0)) and v.max() > v.min()


def _plot_lines(spec, ok, key, metrics, path):
    fig, axs = _figure(len(metrics), 4.2, 3.6)
    for ax, m in zip(axs[0], metrics):
        for label, sub in groups(spec, ok):
            s = sub.groupby(key)[m].median().sort_index()
            ax.plot(s.index.to_numpy(float), s.to_numpy(float), "o-", ms=3, label=label)
        _paper_lines(ax.axhline, m, color="gray", lw=0.8)
        if _log_ok(ok[m]):
            ax.set_yscale("log")
        ax.set_xlabel(key)
        ax.set_ylabel(_metric_label(m))
        ax.grid(alpha=0.3)
    return _finish(fig, axs, f"{spec.name}: {spec.kind} of {spec.scenario}", path)


def _plot_heatmaps(spec, ok, axes, m, path):
    by_group = groups(spec, ok)
    nx, ny = ok[axes[1]].nunique(), ok[axes[0]].nunique()
    w, h = max(4.8, 0.62 * nx + 2.2), max(4.0, 0.38 * ny + 1.8)      # room for the cell labels
    fig, axs = _figure(len(by_group), w, h)
    vals = ok[m].to_numpy(float)
    norm = LogNorm(np.nanmin(vals), np.nanmax(vals)) if _log_ok(vals) else None
    for ax, (label, sub) in zip(axs[0], by_group):
        if m == "stable_step":
            piv, open_ = stable_step_cells(sub, axes)
        else:
            piv, open_ = sub.pivot_table(index=axes[0], columns=axes[1], values=m, aggfunc="median"), None
        im = ax.imshow(piv.to_numpy(float), origin="lower", aspect="auto", norm=norm, cmap="viridis")
        ax.set_xticks(range(len(piv.columns)), [fmt(c) for c in piv.columns], rotation=45, fontsize=7)
        ax.set_yticks(range(len(piv.index)), [fmt(c) for c in piv.index], fontsize=7)
        ax.set_xlabel(axes[1])
        ax.set_ylabel(axes[0])
        ax.set_title(label, fontsize=9)
        for (r, c), v in np.ndenumerate(piv.to_numpy(float)):
            if np.isfinite(v):
                text = step_text(v, bool(open_.iat[r, c])) if open_ is not None else f"{v:.2g}"
                shade = im.cmap(im.norm(v))
                ax.text(c, r, text, ha="center", va="center", fontsize=6,
                        color="k" if 0.299 * shade[0] + 0.587 * shade[1] + 0.114 * shade[2] > 0.5 else "w")
        fig.colorbar(im, ax=ax, label=_metric_label(m) + (" (cells: ms)" if m == "stable_step" else ""))
    return _finish(fig, axs, f"{spec.name}: {_metric_label(m)}", path, legend=0)


def _plot_histograms(spec, ok, metrics, path):
    fig, axs = _figure(len(metrics), 4.2, 3.4)
    for ax, m in zip(axs[0], metrics):
        vals = ok[m].to_numpy(float)
        vals = vals[np.isfinite(vals)]
        log = _log_ok(vals)      # errors and steps spread over decades; the paper's lines too
        bins = np.geomspace(vals.min(), vals.max(), 30) if log else 30
        for label, sub in groups(spec, ok):
            ax.hist(sub[m].to_numpy(float), bins=bins, alpha=0.55, label=label)
        _paper_lines(ax.axvline, m, color="k", lw=0.9)
        if log:
            ax.set_xscale("log")
        ax.set_xlabel(_metric_label(m))
        ax.set_ylabel("points")
    return _finish(fig, axs, f"{spec.name}: {spec.samples} random samples", path)


def _plot_scatter(spec, ok, m, path):
    keys = list(spec.random)
    fig, axs = _figure(len(keys), 3.3, 2.7, cols=min(4, len(keys)))
    for ax, key in zip(axs.flat, keys):
        for label, sub in groups(spec, ok):
            ax.scatter(sub[key].to_numpy(float), sub[m].to_numpy(float), s=6, alpha=0.6, label=label)
        if _log_ok(ok[m]):
            ax.set_yscale("log")
        if spec.random[key].name == "loguniform":
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel(key, fontsize=7)
        ax.tick_params(labelsize=7)
    for ax in list(axs.flat)[len(keys):]:
        ax.axis("off")
    axs[0][0].set_ylabel(_metric_label(m), fontsize=7)
    return _finish(fig, axs, f"{spec.name}: {_metric_label(m)} against each random key", path, legend=6)


def _plot_pairs(paired, path):
    w, wo = paired
    fig, axs = _figure(len(COORDS), 4.2, 3.9)
    for i, (ax, c) in enumerate(zip(axs[0], COORDS)):
        x, y = wo[f"e_max_{c}"].to_numpy(float), w[f"e_max_{c}"].to_numpy(float)
        ax.scatter(x, y, s=8, alpha=0.6)
        pw, pwo = PAPER["e_max"]["wAFA"][i], PAPER["e_max"]["woAFA"][i]
        ax.plot([pwo], [pw], "r*", ms=12, label="paper")
        lo = np.nanmin(np.r_[x, y, pw, pwo]) / 2
        hi = np.nanmax(np.r_[x, y, pw, pwo]) * 2
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.6, label="equal")
        ax.axhline(pw, color="r", ls=":", lw=0.8)
        if lo > 0:
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.set_xlabel(f"DSC-woAFA max |e_{c[-1]}| (rad)")
        ax.set_ylabel(f"DSC-wAFA max |e_{c[-1]}| (rad)")
        ax.grid(alpha=0.3)
    return _finish(fig, axs, "DSC-wAFA against DSC-woAFA, point by point (below the diagonal: wAFA better; "
                   "below the dotted line: within the paper's bound)", path, fontsize=8)

