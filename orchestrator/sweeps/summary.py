"""summary.md of a sweep (`write_summary`): the spec, the counts, the failed points, min / median
/ max of the metrics per group (DSC-wAFA, DSC-woAFA, algorithm, ...), the stable-step tables,
and, with both controllers in the design, the paper's claims checked pair by pair
(`paper_comparison`). The groups and axes it finds are the plots' too (plots.py)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np

from plant.table1 import SCORE_WINDOW

from ..metrics import COORDS, FLEX
from ..report import AGREE_FACTOR, PAPER
from .spec import APPROXIMATOR_KEY, SweepSpec

__all__ = ["write_summary", "pairs", "paper_comparison", "duration"]

VARIANT_LABEL = {True: "DSC-wAFA", False: "DSC-woAFA"}


def duration(s: float) -> str:
    """A duration for people: '42 s', '7 min', '2.5 h'."""
    return f"{s:.0f} s" if s < 120 else (f"{s / 60:.0f} min" if s < 7200 else f"{s / 3600:.1f} h")

def fmt(x, f="{:.3g}") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x)).lower()
    if isinstance(x, (int, float, np.floating, np.integer)):
        return f.format(x)
    return str(x)


def _label(key: str, v) -> str:
    if key == APPROXIMATOR_KEY:
        return VARIANT_LABEL[bool(v)]
    return f"{key.split('.')[-1]}={fmt(v)}"


def _categorical(spec: SweepSpec, table) -> List[str]:
    """Design keys whose values are true/false or words (algorithm): groups, not axes."""
    return [k for k in spec.columns if k in table and table[k].map(lambda v: isinstance(v, (bool, str, np.bool_))).all()
            and table[k].nunique() > 1]


def numeric_axes(spec: SweepSpec, table) -> List[str]:
    """Numeric [grid] / [[points]] keys that vary (and are not followers)."""
    keys = (list(spec.points[0]) if spec.points else []) + list(spec.grid)
    cat = set(_categorical(spec, table))
    return [k for k in keys if k not in cat and k not in spec.follow and table[k].nunique() > 1]


def groups(spec, table):
    """[(label, sub-table)] over the combinations of the categorical keys."""
    cat = _categorical(spec, table)
    if not cat:
        return [("all", table)]
    return [(", ".join(_label(k, v) for k, v in zip(cat, vals if isinstance(vals, tuple) else (vals,))), sub)
            for vals, sub in table.groupby(cat if len(cat) > 1 else cat[0], sort=False)]


def main_metrics(kind: str) -> List[str]:
    return ["stable_step"] if kind == "stable-step" else [f"e_max_{c}" for c in COORDS]


def pairs(table, keys: Sequence[str]):
    """(wAFA, woAFA): the ok DSC-wAFA and DSC-woAFA rows with the same other design values
    (`keys`, and the random sample), aligned row by row; None without both variants."""
    if APPROXIMATOR_KEY not in keys or table[APPROXIMATOR_KEY].nunique() < 2:
        return None
    ok = table[table["status"] == "ok"]
    w = ok[ok[APPROXIMATOR_KEY].astype(bool)]
    wo = ok[~ok[APPROXIMATOR_KEY].astype(bool)]
    others = [k for k in keys if k != APPROXIMATOR_KEY] + (["sample"] if "sample" in table else [])
    if not others:
        n = min(len(w), len(wo), 1)
        return w.iloc[:n].reset_index(drop=True), wo.iloc[:n].reset_index(drop=True)
    m = w.merge(wo, on=others, suffixes=("", "__wo"))
    cols = list(table.columns)
    wo_side = m[[c if c in others else c + "__wo" for c in cols]]
    wo_side.columns = cols
    return m[cols].reset_index(drop=True), wo_side.reset_index(drop=True)


def paper_comparison(table, keys: Sequence[str]) -> Optional[dict]:
    """The paper's claims on a design with both DSC-wAFA and DSC-woAFA (docs/sweeps.md): the
    fraction of pairs where wAFA has the smaller max |e| per joint (and both), the wAFA rows
    within the paper's bounds (1.1e-3, 5e-4, 1.1e-4 rad), the woAFA rows whose joints stay
    stuck near the paper's 0.03, 0.1 rad (within AGREE_FACTOR, as report.md judges 'same
    order'), and the best wAFA point by score = max_i max|e_i| / bound_i."""
    p = pairs(table, keys)
    if p is None or not len(p[0]):
        return None
    w, wo = p
    # the errors (rows q0, q1, q2; a column per pair) and the paper's bounds as columns
    ew, ewo, rw, rwo = (np.array([t[f"{m}_{c}"].to_numpy(float) for c in COORDS])
                        for m, t in (("e_max", w), ("e_max", wo), ("e_rms", w), ("e_rms", wo)))
    bw, bwo = (np.array(PAPER["e_max"][v], float)[:, None] for v in ("wAFA", "woAFA"))
    better, rms_better = ew < ewo, rw < rwo
    within, joints_within = (ew <= bw).all(0), (ew[1:] <= bw[1:]).all(0)
    stuck = ((ewo[1:] >= bwo[1:] / AGREE_FACTOR) & (ewo[1:] <= bwo[1:] * AGREE_FACTOR)).all(0)
    score, joint_score = (ew / bw).max(0), (ew[1:] / bw[1:]).max(0)
    order = np.argsort(score)
    return {"pairs": len(w), "better": [float(b.mean()) for b in better],
            "better_joints": float((better[1] & better[2]).mean()),
            "rms_better": [float(b.mean()) for b in rms_better],
            "rms_better_joints": float((rms_better[1] & rms_better[2]).mean()),
            "within": int(within.sum()), "joints_within": int(joints_within.sum()), "stuck": int(stuck.sum()),
            "both_claims": int((within & stuck).sum()), "score": score, "joint_score": joint_score,
            "order": order, "w": w, "wo": wo}


def write_summary(spec: SweepSpec, outcome) -> Path:
    """Write summary.md (module docstring) into the outcome's folder.

    Parameters
    ----------
    spec : SweepSpec
        The spec that was run.
    outcome : SweepOutcome
        What run.py `run_sweep` did: its table, counts and figures.

    Returns
    -------
    Path
        The summary.md written.
    """
    t = outcome.table
    L = [f"# Sweep `{spec.name}`", ""]
    if spec.description:
        L += [spec.description.strip(), ""]
    L.append(f"- spec: `{spec.path}`" if spec.path else "- spec: (in memory)")
    L.append(f"- kind: {spec.kind}, scenario `{spec.scenario}`"
             + (f", stop time {spec.stop_time:g} s" if spec.stop_time else "")
             + (f", step {spec.step:g} s" if spec.step and "step" not in spec.columns else "")
             + (f", {spec.algorithm}" if spec.algorithm and "algorithm" not in spec.columns else "")
             + (f", output every {spec.output_interval:g} s" if spec.output_interval else ""))
    if spec.window:
        L.append(f"- metric window: [{spec.window[0]:g}, {spec.window[1]:g}] s")
    if spec.fixed:
        L.append("- every point: " + ", ".join(f"`{k}={fmt(v)}`" for k, v in spec.fixed.items()))
    if spec.points:
        L.append(f"- explicit points: {len(spec.points)} (keys {', '.join(f'`{k}`' for k in spec.points[0])})")
    for k, vals in spec.grid.items():
        L.append(f"- grid `{k}`: {', '.join(fmt(v) for v in vals)}")
    if spec.random:
        L.append(f"- random: {spec.samples} samples, seed {spec.seed}: "
                 + ", ".join(f"`{k}` ~ {d}" for k, d in spec.random.items()))
    for k, src in spec.follow.items():
        L.append(f"- `{k}` follows `{src}`")
    ok = int((t["status"] == "ok").sum())
    L += ["", f"**{outcome.total} points: {ok} ok, {outcome.failed} failed"
          + (f", {int((t['status'] == 'not run').sum())} not run (interrupted)" if outcome.interrupted else "")
          + f"**; {outcome.computed} computed now, {outcome.reused} reused from the cache; wall "
          f"{duration(outcome.wall_s)}" + (f" on {outcome.cluster}" if outcome.cluster else "") + ". "
          f"Versions (the cache key): {outcome.versions}.", ""]
    if outcome.engine_failed:
        L += [f"{outcome.engine_failed} points were lost to the engine (a worker that died twice, a lost "
              f"connection, a worker running other code): not cached, the same command tries them again.", ""]
    if t["wall_s"].notna().any():
        L += [f"Run time of the points on their workers: {duration(t['wall_s'].sum())} in all, median "
              f"{t['wall_s'].median():.3g} s, max {t['wall_s'].max():.3g} s per point.", ""]
    failed = t[t["status"] == "failed"]
    if len(failed):
        L += ["## Failed points", "", "| " + " | ".join(spec.columns + ["error"]) + " |",
              "|" + "---|" * (len(spec.columns) + 1)]
        for _, r in failed.head(20).iterrows():
            L.append("| " + " | ".join([fmt(r[k]) for k in spec.columns] + [str(r["error"]).replace("|", "/")]) + " |")
        if len(failed) > 20:
            L.append(f"| ... {len(failed) - 20} more in results.csv |" + " |" * len(spec.columns))
        L.append("")
    metrics = main_metrics(spec.kind) + ([] if spec.kind == "stable-step" else [f"e_rms_{c}" for c in COORDS]
                                          + [f"peak_{n}" for n in FLEX] + ["energy_residual"])
    L += ["## Metrics over the ok points: min / median / max", "",
          "| group | n | " + " | ".join(metrics) + " |", "|---|---|" + "---|" * len(metrics)]
    for label, sub in groups(spec, t):
        sub = sub[sub["status"] == "ok"]
        cells = [f"{fmt(sub[m].min())} / {fmt(sub[m].median())} / {fmt(sub[m].max())}" if len(sub) else "-"
                 for m in metrics]
        L.append(f"| {label} | {len(sub)} | " + " | ".join(cells) + " |")
    L.append("")
    if spec.kind == "stable-step":
        L += _stable_step_tables(spec, t)
    else:
        L += _paper_section(spec, t)
    if outcome.figures:
        L += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in outcome.figures] + [""]
    path = outcome.out_dir / "summary.md"
    path.write_text("\n".join(L))
    return path


def stable_step_cells(sub, axes):
    """(steps, open): the median stable step per cell (rows axes[0], columns axes[1]) and whether
    the loop was stable over the whole analysed range (no unstable step found: rho_above empty),
    the step then being the range's end, a lower bound."""
    sub = sub.assign(_open=sub["rho_above"].isna() & (sub["stable_step"] > 0))
    steps = sub.pivot_table(index=axes[0], columns=axes[1], values="stable_step", aggfunc="median")
    open_ = sub.pivot_table(index=axes[0], columns=axes[1], values="_open", aggfunc="max")
    return steps, open_.reindex_like(steps).fillna(False).astype(bool)


def step_text(v: float, is_open: bool) -> str:
    return ("≥ " if is_open else "") + f"{v * 1e3:.3g}"


def _stable_step_tables(spec, t) -> List[str]:
    axes = numeric_axes(spec, t)
    if len(axes) != 2:
        return []
    L = []
    for label, sub in groups(spec, t):
        steps, open_ = stable_step_cells(sub[sub["status"] == "ok"], axes)
        L += [f"## Largest stable step (ms), {label}: rows `{axes[0]}`, columns `{axes[1]}`", "",
              "| | " + " | ".join(fmt(c) for c in steps.columns) + " |", "|---|" + "---|" * len(steps.columns)]
        for idx, r in steps.iterrows():
            L.append(f"| {fmt(idx)} | " + " | ".join(step_text(v, open_.loc[idx, c]) if np.isfinite(v) else "-"
                                                    for c, v in r.items()) + " |")
        L += ["", "(≥: stable over the whole analysed range; the step given is its end.)", ""]
    return L


def _paper_section(spec, t) -> List[str]:
    c = paper_comparison(t, spec.columns)
    if c is None:
        return []
    bw, bwo = PAPER["e_max"]["wAFA"], PAPER["e_max"]["woAFA"]
    pct, (p0, p1) = (lambda x: f"{100 * x:.0f} %"), SCORE_WINDOW
    L = ["## DSC-wAFA against DSC-woAFA, and the paper's claims", "",
         f"{c['pairs']} pairs (the same other design values, both ok); max |e| over the window "
         f"[{spec.window[0]:g}, {spec.window[1]:g}] s. Paper, over [{p0:g}, {p1:g}] s: DSC-wAFA "
         f"within {', '.join(map(str, bw))} rad; DSC-woAFA {', '.join(map(str, bwo))} rad, joints not converging.", "",
         "| | base q0 | joint q1 | joint q2 | both joints |", "|---|---|---|---|---|",
         "| DSC-wAFA has the smaller max abs e | " + " | ".join(pct(x) for x in c["better"])
         + f" | {pct(c['better_joints'])} |",
         "| DSC-wAFA has the smaller RMS e | " + " | ".join(pct(x) for x in c["rms_better"])
         + f" | {pct(c['rms_better_joints'])} |", "",
         f"- DSC-wAFA points within all three of the paper's bounds: **{c['within']}** of {c['pairs']}; within the "
         f"joint bounds only: {c['joints_within']}.",
         f"- DSC-woAFA points with both joints stuck near the paper's 0.03, 0.1 rad (within a factor "
         f"{AGREE_FACTOR:g}): {c['stuck']}.",
         f"- pairs with both claims together: **{c['both_claims']}**.", "",
         "Best DSC-wAFA points (score = max_i max|e_i| / paper bound_i; 1 or less reproduces the paper):", "",
         "| score | joint score | wAFA max abs e (q0, q1, q2) | woAFA max abs e (q0, q1, q2) | design |",
         "|---|---|---|---|---|"]
    keys = [k for k in spec.columns if k != APPROXIMATOR_KEY]
    for i in c["order"][:5]:
        w, wo = c["w"].iloc[i], c["wo"].iloc[i]
        design_text = ", ".join(f"{k.split('.', 1)[-1]}={fmt(w[k])}" for k in keys) + \
            (f" (sample {int(w['sample'])})" if "sample" in w and not _isnan(w["sample"]) else "")
        L.append(f"| {c['score'][i]:.3g} | {c['joint_score'][i]:.3g} | "
                 + ", ".join(fmt(w[f'e_max_{q}'], '{:.2e}') for q in COORDS) + " | "
                 + ", ".join(fmt(wo[f'e_max_{q}'], '{:.2e}') for q in COORDS) + f" | {design_text} |")
    L.append("")
    return L


def _isnan(x) -> bool:
    return isinstance(x, float) and math.isnan(x)

