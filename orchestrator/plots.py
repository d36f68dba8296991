"""The paper's figures (Figs. 4-15) from master Results: one PNG per figure, wAFA and woAFA
drawn together where the paper does. Every function takes {"wAFA": Results, "woAFA": Results}
(either may be missing) and an output path, and returns the path written."""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List

import numpy as np

import matplotlib

from plant.table1 import SCORE_WINDOW

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

COLORS = {"wAFA": "tab:blue", "woAFA": "tab:red", "wAFA_robust": "tab:green"}   # (the robust term: ours)
COORD = ["base attitude q0", "joint angle q1", "joint angle q2"]
MODES = [("xi1_1", "first mode of link B1", 9), ("xi1_2", "second mode of link B1", 10),
         ("xi2_1", "first mode of link B2", 11), ("xi2_2", "second mode of link B2", 12)]
DPI = 110


def has(r, name) -> bool:
    return r is not None and name in r.names


def save_figure(fig, path: Path) -> Path:
    """Lay out, write at DPI and close `fig` (the report's figures and a sweep's); the path."""
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def tracking(results: Dict[str, object], i: int, path: Path, fig_no: int) -> Path:
    """Figs. 4-6: q_i and q_d,i against time for both controllers."""
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ref_drawn = False
    for v, r in results.items():
        if has(r, f"plant.q{i}"):
            ax.plot(r.time, r[f"plant.q{i}"], color=COLORS.get(v), lw=1.2, label=f"DSC-{v}")
        if not ref_drawn and has(r, f"reference.qd{i}"):
            ax.plot(r.time, r[f"reference.qd{i}"], "k--", lw=1.0, label="desired $q_{d%d}$" % i)
            ref_drawn = True
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"q{i} (rad)")
    ax.set_title(f"Fig. {fig_no} equivalent: tracking of the {COORD[i]}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def errors(r, variant: str, path: Path, fig_no: int, window=SCORE_WINDOW) -> Path:
    """Figs. 7-8: e = q - q_d for the three coordinates, with the enlarged last seconds beside
    (the paper's partial enlarged view)."""
    fig, axes = plt.subplots(3, 2, figsize=(10, 7), gridspec_kw={"width_ratios": [2, 1]})
    t0, t1 = window
    sel = (r.time >= t0 - 1e-9) & (r.time <= t1 + 1e-9)
    for i in range(3):
        e = r[f"plant.q{i}"] - r[f"reference.qd{i}"]
        axes[i, 0].plot(r.time, e, color=COLORS.get(variant), lw=1.0)
        axes[i, 0].set_ylabel(f"e{i} (rad)")
        axes[i, 0].grid(alpha=0.3)
        if sel.any():
            axes[i, 1].plot(r.time[sel], e[sel], color=COLORS.get(variant), lw=1.0)
            m = np.max(np.abs(e[sel]))
            axes[i, 1].set_title(f"enlarged [{t0:g}, {t1:g}] s: max |e{i}| = {m:.2g} rad", fontsize=8)
            axes[i, 1].ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        axes[i, 1].grid(alpha=0.3)
    axes[2, 0].set_xlabel("t (s)")
    axes[2, 1].set_xlabel("t (s)")
    fig.suptitle(f"Fig. {fig_no} equivalent: tracking errors of DSC-{variant}")
    return save_figure(fig, path)


def signal_pair(results, name: str, ylabel: str, title: str, path: Path) -> Path:
    """Figs. 9-13: one plant signal (a modal coordinate or chi) for both controllers."""
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for v, r in results.items():
        if has(r, name):
            ax.plot(r.time, r[name], color=COLORS.get(v), lw=0.9, label=f"DSC-{v}", alpha=0.85)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def torques(r, variant: str, path: Path, fig_no: int) -> Path:
    """Figs. 14-15: per channel, the slow command tau_c (Eq. 34), the fast command tau_f
    (Eq. 57) and the applied torque tau (after the dead zone, Eq. 21)."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    names = ["base", "joint 1", "joint 2"]
    for i in range(3):
        ax = axes[i]
        for key, label, style in ((f"slow_controller.tau_c{i}", r"slow $\tau_c$", dict(color="tab:green", lw=0.9)),
                                  (f"fast_controller.tau_f{i}", r"fast $\tau_f$", dict(color="tab:orange", lw=0.9)),
                                  (f"actuator.tau{i}", r"applied $\tau$", dict(color="k", lw=0.8))):
            if has(r, key):
                ax.plot(r.time, r[key], label=label, alpha=0.85, **style)
        ax.set_ylabel(f"{names[i]} (N m)")
        ax.grid(alpha=0.3)
        # robust limits: the first instants can hold an initial spike that flattens the rest
        vals = [r[k] for k in (f"slow_controller.tau_c{i}", f"fast_controller.tau_f{i}", f"actuator.tau{i}")
                if has(r, k)]
        if vals:
            v = np.concatenate(vals)
            lim = np.percentile(np.abs(v), 99.9) * 1.15 + 1e-9
            if lim < np.max(np.abs(v)):
                ax.set_ylim(-lim, lim)
                ax.text(0.01, 0.95, f"axis clipped: peak {np.max(np.abs(v)):.3g} N m", transform=ax.transAxes,
                        ha="left", va="top", fontsize=7)
        ax.legend(fontsize=7, loc="lower right", ncol=3)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"Fig. {fig_no} equivalent: control torques of DSC-{variant}")
    return save_figure(fig, path)


def all_figures(results: Dict[str, object], out_dir: Path, window=SCORE_WINDOW) -> List[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, n in enumerate((4, 5, 6)):
        if any(has(r, f"plant.q{i}") for r in results.values()):
            paths.append(tracking(results, i, out_dir / f"fig{n:02d}_tracking_q{i}.png", n))
    for v, n in (("wAFA", 7), ("woAFA", 8)):
        r = results.get(v)
        if r is not None and all(has(r, f"plant.q{i}") and has(r, f"reference.qd{i}") for i in range(3)):
            paths.append(errors(r, v, out_dir / f"fig{n:02d}_errors_{v}.png", n, window))
    for name, title, n in MODES:
        if any(has(r, f"plant.{name}") for r in results.values()):
            paths.append(signal_pair(results, f"plant.{name}", f"{name} (m)", f"Fig. {n} equivalent: the {title}",
                                     out_dir / f"fig{n:02d}_{name}.png"))
    if any(has(r, "plant.chi") for r in results.values()):
        paths.append(signal_pair(results, "plant.chi", "chi (m)", "Fig. 13 equivalent: elastic displacement of the base",
                                 out_dir / "fig13_chi.png"))
    for v, n in (("wAFA", 14), ("woAFA", 15)):
        r = results.get(v)
        if r is not None and any(has(r, f"actuator.tau{i}") for i in range(3)):
            paths.append(torques(r, v, out_dir / f"fig{n:02d}_torques_{v}.png", n))
    return paths
