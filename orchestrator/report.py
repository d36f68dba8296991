"""The paper's figures and numbers from two co-simulations (DSC-wAFA and DSC-woAFA).

`write_report(results, out_dir, meta)` takes {"wAFA": Results, "woAFA": Results} (master
Results recording at least reference.qd*, plant.q*, plant.xi*, plant.chi, actuator.tau*,
slow_controller.tau_c*, fast_controller.tau_f*; a missing run or signal is reported as missing,
not invented) and writes into out_dir:

- fig04..fig15 PNGs equivalent to the paper's Figs. 4-15 (orchestrator/plots.py);
- metrics.json: the numbers below, ours and the paper's;
- report.md: the metrics beside the paper's values, with where and why we differ.

Metrics (the paper's, from its simulation section):
- tracking error e = q - q_d (Eq. 42 / Eq. 24's s1): max |e_i| over t in [18, 20] s (Fig. 7:
  wAFA 1.1e-3, 5e-4, 1.1e-4 rad; Fig. 8: woAFA 1.4e-3, 0.03, 0.1 rad);
- modal coordinates xi_ij (Eq. 2) and the base spring chi: peak |.| and its time (Figs. 9-13:
  B1 mode 1 0.11 m at 1.5 s, mode 2 0.005 m at 0.2 s, B2 mode 1 0.027 m at 0.7 s, mode 2
  0.008 m at 0.06 s, spring 0.011 m at 1.58 s, all from DSC-wAFA), the amplitude after 4 s
  (paper, DSC-woAFA: +-0.02, +-0.012, +-0.005, +-0.005, +-0.0015 m; DSC-wAFA "to zero") and the
  residual max |.| over [18, 20] s;
- torques (Figs. 14-15): RMS over the run and over [18, 20] s of the applied tau (Eq. 21), the
  slow command tau_c (Eq. 34) and the fast command tau_f (Eq. 57).
If a run ends before 20 s, the window is its last 2 s and the report says so.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Dict, Optional

import numpy as np

from controllers import chosen_values as cv
from plant.table1 import SCORE_WINDOW

from . import plots
from .loop import INSTANCES, components
from .metrics import COORDS, FLEX, trajectory_metrics
from .runs import write_atomic

VARIANTS = ("wAFA", "woAFA")
# DSC-wAFA with the robust anti-dead-zone term (controllers/dsc.py): ours, NOT the paper's; the
# report puts it beside the paper's two in a section of its own, with the torque it costs.
ROBUST = "wAFA_robust"
ALL_VARIANTS = VARIANTS + (ROBUST,)
FLEX_LABEL = {"xi1_1": "B1 mode 1", "xi1_2": "B1 mode 2", "xi2_1": "B2 mode 1", "xi2_2": "B2 mode 2",
              "chi": "base spring chi"}
TORQUES = {"tau": "actuator.tau", "tau_c": "slow_controller.tau_c", "tau_f": "fast_controller.tau_f"}

# The paper's numbers (simulation section, Figs. 7-13); None where it gives none.
PAPER = {
    "e_max": {"wAFA": (1.1e-3, 5e-4, 1.1e-4), "woAFA": (1.4e-3, 0.03, 0.1)},
    "peak": {"xi1_1": (0.11, 1.5), "xi1_2": (0.005, 0.2), "xi2_1": (0.027, 0.7), "xi2_2": (0.008, 0.06),
             "chi": (0.011, 1.58)},                       # DSC-wAFA: (m, s)
    "after4_woAFA": {"xi1_1": 0.02, "xi1_2": 0.012, "xi2_1": 0.005, "xi2_2": 0.005, "chi": 0.0015},
}
AGREE_FACTOR = 3.0      # "same order" if within this factor of the paper's value


def _window(r, window=SCORE_WINDOW):
    """The paper's window (table1.SCORE_WINDOW, [18, 20] s), or a shorter run's last as long."""
    (t0, t1), T = window, float(r.time[-1]) if len(r.time) else 0.0
    if T + 1e-9 >= t1:
        return (t0, t1), True
    return (max(0.0, T - (t1 - t0)), T), False


def metrics(r) -> dict:
    """The metrics of one run (module docstring; computed by orchestrator/metrics.py
    `trajectory_metrics`, as a sweep's are); absent signals give None."""
    (t0, t1), full = _window(r)
    get = lambda name: r[name] if name in r.names else None
    q = [(get(f"plant.{c}"), get(f"reference.qd{i}")) for i, c in enumerate(COORDS)]
    m = trajectory_metrics(r.time, (t0, t1), [a - b if a is not None and b is not None else None for a, b in q],
                           {n: get(f"plant.{n}") for n in FLEX},
                           {key: [get(f"{prefix}{i}") for i in range(3)] for key, prefix in TORQUES.items()})
    return {"t_end": m["t_end"], "window": [t0, t1], "window_is_paper": full,
            **{k: m[k] for k in ("e_max", "e_rms", "flex", "torque", "cancel")}}


def _f(x, fmt="{:.2e}"):
    return "-" if x is None else fmt.format(x)


def _verdict(ours, paper):
    if ours is None or paper is None:
        return "n/a"
    if paper == 0:
        return "n/a"
    ratio = ours / paper
    if 1 / AGREE_FACTOR <= ratio <= AGREE_FACTOR:
        return "same order"
    return f"{'larger' if ratio > 1 else 'smaller'} x{ratio if ratio > 1 else 1 / ratio:.0f}"


def _arrangement(meta, variant):
    try:
        a = meta["runs"][variant]["parameters"]["actuator"]["arrangement"]
        return ("slow_command", "joint_command")[int(a)]
    except (KeyError, TypeError, ValueError, IndexError):
        return cv.DEAD_ZONE_ARRANGEMENT


def loop_figures(parameters: Optional[Dict[str, Dict[str, object]]] = None) -> dict:
    """The numbers the explanations quote, computed from the configured models (the run's FMU
    parameters over the defaults; orchestrator/loop.py), not copied: the dead band b of joint 1,
    the rigid loop's stuck error b / (1 + c1 c2) and the band the paper's 0.1 rad on joint 2
    would need, the approximator's integral gain beta1 |O|^2 at the target and the largest
    |s1| of an equilibrium inside the band b / (1 + c1 c2 + c1 beta1 |O|^2 / lambda1), the base's
    W-oscillator omega = sqrt(beta1 |O|^2 / M00) and decay c2 / (2 M00), M00 the nominal base
    inertia M_ss[0, 0] at q_d; and `slope`, d tau_f / d tau_c per channel at rest: how much of
    the slow command the fast controller adds (+) or removes (-) through z_bar (Eq. 14)."""
    # the shipped systems' instances (fmus/registry.py); components() leaves the run settings out
    params = {k: dict(d) for k, d in (parameters or {}).items() if k in INSTANCES}
    c = components(params)
    p = c.slow.params
    qd, dqd, _ = c.reference.at(1e9)
    O = c.slow.basis(np.concatenate([qd, dqd, qd, dqd]))
    gain = p.beta1 * float(O @ O)
    M00 = float(c.slow.rigid.M_ss(qd)[0, 0])
    b = float(c.dead_zone.b_r[0])
    # d tau_f / d tau_c per channel at rest (q = q_d, no deflection): the z_bar term of Eq. 14
    lay = c.layout
    zero = np.zeros(lay.n - lay.n_q)
    rest = lambda tau_c: c.fast.output(qd, np.zeros(lay.n_q), zero, zero, tau_c)
    slope = [float((rest(e) - rest(0 * e))[i]) for i, e in enumerate(np.eye(lay.n_q))]
    return {"slope": slope,"b": b, "c1": p.c1, "c2": p.c2, "stuck": b / (1 + p.c1 * p.c2), "band_for_paper_joint2": 0.1 * (1 + p.c1 * p.c2),
            "equilibrium": b / (1 + p.c1 * p.c2 + p.c1 * gain / p.lambda1),
            "beta1": p.beta1, "O2": float(O @ O), "gain": gain, "M00": M00, "omega": math.sqrt(gain / M00),
            "decay": p.c2 / (2 * M00)}


def _explanations(m: Dict[str, dict], meta: dict) -> list:
    """Why we differ, from docs/chosen_values.md (the monolithic study) applied to these runs."""
    lines = []
    runs = meta.get("runs", {})
    run_params = next((r.get("parameters") for r in runs.values() if r.get("parameters")), None)
    f = loop_figures(run_params)
    arr = _arrangement(meta, "wAFA" if "wAFA" in m else "woAFA")
    w, wo = m.get("wAFA"), m.get("woAFA")
    pw = PAPER["e_max"]["wAFA"]
    if arr == "joint_command":
        if w and w["e_max"][1] is not None and (w["e_max"][1] > AGREE_FACTOR * pw[1] or w["e_max"][2] > AGREE_FACTOR * pw[2]):
            lines.append(
                "- **DSC-wAFA joints do not converge to the paper's 5e-4 / 1.1e-4 rad.** With the dead zone on the "
                "whole joint command (a physical actuator, our default `joint_command`), the approximator "
                "(Eqs. 35-36: near q_d the fuzzy basis O(A) is almost constant, so W^T O + mu is a leaky integral "
                f"of s2 with gain beta1 |O|^2 = {f['beta1']:g} x {f['O2']:.2f} = {f['gain']:.1f} and leak lambda1) "
                "turns the joint stuck in the dead band into "
                "a hunting limit cycle: the integral winds up while the joint sits in the band, pushes it out, "
                "the frictionless joint overshoots. The monolithic continuous-time study (docs/chosen_values.md) "
                "found no choice of eta2, fuzzy widths, dead-zone width or slope, reference shape or nominal "
                "mismatch that removes it; peak joint errors stay ~1e-2 rad at 20 s and at 40 s. Equilibria "
                "inside the band exist with |s1| < b / (1 + c1 c2 + c1 beta1 |O|^2 / lambda1) = "
                f"{f['equilibrium']:.2g} rad (the order of the paper's bounds), so the paper's run may have "
                "landed in one; ours do not. In this configuration the late phase of the hunting "
                "is sensitive to rounding, so co-simulation and monolithic runs agree in amplitude, not pointwise.")
        if wo and wo["e_max"][1] is not None:
            pj = PAPER["e_max"]["woAFA"]
            ratio = wo.get("cancel")
            txt = (f"- **DSC-woAFA joints stop in the dead zone, as in the paper's Fig. 8**: "
                   f"{_f(wo['e_max'][1])} and {_f(wo['e_max'][2])} rad against 0.03 and 0.1 "
                   f"(joint 1 {_verdict(wo['e_max'][1], pj[1])}, joint 2 {_verdict(wo['e_max'][2], pj[2])}). "
                   "A joint stops where |tau_c + tau_f| enters the band; on the rigid slow loop that is "
                   f"|s1| = b / (1 + c1 c2) = {f['b']:g}/{1 + f['c1'] * f['c2']:g} = {f['stuck']:.3g} rad for our "
                   f"+-{f['b']:g} N m (the paper gives no dead-zone numbers; controllers/chosen_values.py), and the "
                   f"paper's 0.1 rad on joint 2 would need a band of ~+-{f['band_for_paper_joint2']:.0f} N m.")
            if ratio and all(x is not None for x in ratio[1:]):
                txt += (f" Here the fast controller's z_bar(tau_c) term (Eq. 14 with the slow command) cancels "
                        f"a fraction {ratio[1]:.2f} (joint 1) and {ratio[2]:.2f} (joint 2) of the slow command over "
                        f"the window (-<tau_f tau_c>/<tau_c^2>), so tau_c can grow to b / (1 - fraction) before the "
                        f"joint moves, and the stuck error grows by 1 / (1 - fraction) over the rigid-loop value.")
            lines.append(txt)
        if w and wo and w["e_max"][0] is not None and wo["e_max"][0] is not None and w["e_max"][0] > wo["e_max"][0]:
            lines.append(
                "- **The approximator slows the base** (no dead zone on the base channel): the base's W column and "
                f"the base inertia form a lightly damped oscillator, omega = sqrt(beta1 |O|^2 / M00) = "
                f"{f['omega']:.2f} rad/s (period {2 * math.pi / f['omega']:.0f} s), decaying at c2 / (2 M00) = "
                f"{f['decay']:.2f} 1/s (M00 = {f['M00']:.1f} kg m^2, the nominal base inertia at q_d), so "
                "DSC-wAFA's base error at 18-20 s is larger "
                "than DSC-woAFA's; the paper's base bounds (1.1e-3, 1.4e-3 rad) are of that order.")
    else:
        lines.append(
            "- **Dead zone on the slow command only (`slow_command`, Eqs. 13 and 19 literally): the dead zone has no "
            "effect.** The fast controller's P = z - z_bar(tau_c) (Eq. 14 with tau_c in place of tau_s) and its "
            "high-gain LQR drive the deflections to the quasi-static values tau_c would produce, which it can only "
            "do by supplying the torque the dead zone removed: z_bar carries a copy of tau_c around the dead zone. "
            "DSC-woAFA then converges (errors equal to the no-dead-zone case), unlike the paper's Fig. 8.")
    sl = f["slope"]
    lines.append(
        f"- **The fast controller and the slow command**: at rest its z_bar term (Eq. 14 with tau_c) makes tau_f "
        f"a linear function of tau_c, d tau_f / d tau_c = {sl[0]:+.2f}, {sl[1]:+.2f}, {sl[2]:+.2f} (base, joint 1, "
        "joint 2) for this run's design: a negative value removes part of the slow command, and a joint then needs "
        "more command to leave the dead band. (Designed on the hub-free plant, the practical scenario's discrete "
        "LQR at 1 ms had -0.70 on joint 2, and its DSC-woAFA joints stopped at 6.3e-2 and 7.0e-2 rad; "
        "docs/fidelity.md.)")
    lines.append(
        "- **Peak vibrations** (amplitude and time) come from the initial transient, which depends on the "
        "reference (here the set-point q_d from t = 0, controllers/chosen_values.py) and the dead zone, neither "
        "specified by the paper: they are compared for their order of magnitude only.")
    lines.append(
        "- **Residual vibrations** follow the joints: where a joint hunts (wAFA) or its torque chatters at the edge "
        "of the band, the LQR keeps damping a forced motion, so the modes do not decay 'to zero' as the paper's "
        "DSC-wAFA curves do; where the joints stop (woAFA) the torques vanish and the modes decay, instead of the "
        "paper's sustained +-0.02 m etc.")
    return lines


def _robust_section(m: Dict[str, dict], meta: dict, wlabel: str) -> list:
    """The three slow-controller variants side by side (only when the robust run was asked for:
    it is in the results or failed): max |e| and RMS per coordinate, and the applied joint
    torques' cost (RMS and reversals per second over the window, peak over the run)."""
    if ROBUST not in m and ROBUST not in meta.get("errors", {}):
        return []
    L = [f"## The three slow controllers side by side (DSC-{ROBUST}: the robust anti-dead-zone term, ours, "
         "not the paper's)", "",
         f"max |e| / RMS e over {wlabel} (rad); applied torque tau (Eq. 21) per joint: RMS over the window, "
         "peak over the run (N m), sign reversals per second over the window.", "",
         "| variant | " + " | ".join(f"{c} max / RMS" for c in COORDS) + " | joint 1 tau RMS, peak, rev/s | "
         "joint 2 tau RMS, peak, rev/s |", "|---" * (len(COORDS) + 3) + "|"]
    for v in ALL_VARIANTS:
        if v not in m:
            L.append(f"| DSC-{v} | " + " | ".join(["-"] * (len(COORDS) + 2)) + " |")
            continue
        x, tq = m[v], m[v]["torque"]["tau"]
        row = [f"DSC-{v}"] + [f"{_f(x['e_max'][i])} / {_f(x['e_rms'][i])}" for i in range(len(COORDS))]
        row += [f"{_f(tq['rms_window'][j], '{:.3g}')}, {_f(tq['peak'][j], '{:.3g}')}, "
                f"{_f(tq['reversals_per_s'][j], '{:.3g}')}" for j in (1, 2)]
        L.append("| " + " | ".join(row) + " |")
    L += ["", f"(paper DSC-wAFA bounds: {', '.join(_f(x) for x in PAPER['e_max']['wAFA'])} rad; the robust term "
          "and its stable-step analysis: docs/fidelity.md)", ""]
    return L


def write_report(results: Dict[str, object], out_dir: Path, meta: Optional[dict] = None) -> Path:
    """Figures, metrics.json and report.md in out_dir (module docstring); returns report.md.
    metrics.json and report.md are written atomically (runs.write_atomic), report.md last."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = dict(meta or {})
    results = {v: r for v, r in results.items() if r is not None and len(r.time)}
    m = {v: metrics(r) for v, r in results.items()}
    window = next(iter(m.values()))["window"] if m else list(SCORE_WINDOW)
    figs = plots.all_figures(results, out_dir, tuple(window))
    metrics_json = json.dumps({"ours": m, "paper": PAPER, "meta": meta}, indent=2, default=str)
    write_atomic(out_dir / "metrics.json", lambda f: f.write(metrics_json))

    L = ["# DSC-wAFA vs DSC-woAFA: the paper's Figs. 4-15 and numbers", ""]
    runs = meta.get("runs", {})
    for v in VARIANTS:
        if v not in results:
            L.append(f"- DSC-{v}: **no results**" + (f" ({meta.get('errors', {}).get(v)})" if meta.get("errors", {}).get(v) else ""))
            continue
        info = runs.get(v, {}) if isinstance(runs, dict) else {}
        parts = [f"t = 0..{m[v]['t_end']:.4g} s"]
        for key, label in (("step", "step"), ("algorithm", "algorithm"), ("wall_time_s", "wall")):
            if key in info and info[key] is not None:
                parts.append(f"{label} {info[key]:.4g}{' s' if key != 'algorithm' else ''}" if key != "algorithm"
                             else f"{label} {info[key]}")
        err = meta.get("errors", {}).get(v)
        L.append(f"- DSC-{v}: " + ", ".join(parts) + (f"; **stopped: {err}**" if err else ""))
    L.append(f"- dead-zone arrangement: `{_arrangement(meta, 'wAFA')}`")
    for v in VARIANTS:
        info = runs.get(v, {}) if isinstance(runs, dict) else {}
        if info.get("parameters"):
            L.append(f"- DSC-{v} parameters: `{json.dumps(info['parameters'], default=str)}`")
    full = all(x["window_is_paper"] for x in m.values()) if m else False
    (p0, p1), wlabel = SCORE_WINDOW, f"[{window[0]:.3g}, {window[1]:.3g}] s"
    wlabel += "" if full else f" (the runs are shorter than {p1:g} s: last {p1 - p0:g} s)"
    L += ["", f"## Tracking errors, max |e| over {wlabel} (rad)", "",
          "| coordinate | paper wAFA | ours wAFA | | paper woAFA | ours woAFA | |", "|---|---|---|---|---|---|---|"]
    for i, c in enumerate(COORDS):
        row = [c]
        for v in VARIANTS:
            p = PAPER["e_max"][v][i]
            o = m[v]["e_max"][i] if v in m else None
            row += [_f(p), _f(o), _verdict(o, p)]
        L.append("| " + " | ".join(row) + " |")
    L += ["", "## Vibrations (m): peak (time), amplitude after 4 s, residual over the window", "",
          "| signal | paper peak (wAFA) | ours wAFA peak | ours woAFA peak | paper after 4 s (woAFA) | "
          "ours wAFA after 4 s | ours woAFA after 4 s | ours wAFA residual | ours woAFA residual |",
          "|---|---|---|---|---|---|---|---|---|"]
    for n in FLEX:
        pk, pt = PAPER["peak"][n]
        row = [FLEX_LABEL[n], f"{_f(pk)} ({pt:g} s)"]
        for v in VARIANTS:
            f = m.get(v, {}).get("flex", {}).get(n) if v in m else None
            row.append("-" if not f else f"{_f(f['peak'])} ({f['t_peak']:.3g} s) {_verdict(f['peak'], pk) if v == 'wAFA' else ''}".strip())
        row.append(_f(PAPER["after4_woAFA"][n]))
        for key in ("after4", "residual"):
            for v in VARIANTS:
                f = m.get(v, {}).get("flex", {}).get(n) if v in m else None
                row.append("-" if not f else _f(f[key]))
        L.append("| " + " | ".join(row) + " |")
    L += ["", "(paper: DSC-wAFA attenuates every mode and the spring 'to zero'; DSC-woAFA keeps the amplitudes of "
          "the 'after 4 s' column.)", "",
          f"## Torques (N m): RMS over the run / over {wlabel}", "",
          "| torque | channel | wAFA RMS | wAFA RMS window | woAFA RMS | woAFA RMS window |", "|---|---|---|---|---|---|"]
    for key, label in (("tau", "applied tau (Eq. 21)"), ("tau_c", "slow tau_c (Eq. 34)"), ("tau_f", "fast tau_f (Eq. 57)")):
        for i, ch in enumerate(("base", "joint 1", "joint 2")):
            row = [label, ch]
            for v in VARIANTS:
                t = m[v]["torque"][key] if v in m else None
                row += [_f(t["rms"][i], "{:.3g}") if t else "-", _f(t["rms_window"][i], "{:.3g}") if t else "-"]
            L.append("| " + " | ".join(row) + " |")
    L += ["", "(the paper shows the torques but gives no numbers: they 'converge to zero' with DSC-wAFA and "
          "oscillate with DSC-woAFA.)", ""]
    L += _robust_section(m, meta, wlabel)
    L += ["## Where we differ from the paper, and why", ""]
    L += _explanations(m, meta)
    L += ["", "## Figures", ""]
    L += [f"- ![{p.stem}]({p.name})" for p in figs]
    L.append("")
    path = out_dir / "report.md"
    write_atomic(path, lambda f: f.write("\n".join(L)))
    return path
