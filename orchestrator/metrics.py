"""The metrics of one closed-loop run: one function, `trajectory_metrics`, for the report
(orchestrator/report.py `metrics`, `spacerobot compare`) and the sweeps (the results table's
metric columns, orchestrator/sweeps/evaluate.py).

The paper's metrics (its simulation section): the tracking error e = q - q_d (Eq. 42) as max
|e_i| and RMS over a window (the paper's [18, 20] s); each modal coordinate's and the base
spring's peak |.| and its time, its amplitude after 4 s and its residual over the window; the
torques' RMS over the run and over the window and their peaks, and their reversals per second
over the window (a chattering measure for the robust term, not a paper metric); the fraction
of the slow command the fast one cancels; and the plant's energy balance. A new metric is added here, once: the
report's metrics.json has it, and a sweep's table once a column names it (evaluate.py COLUMNS).
"""
from __future__ import annotations

from typing import Mapping, Optional, Sequence, Tuple

import numpy as np

from plant.parameters import StateLayout
from plant.table1 import MODES

__all__ = ["COORDS", "FLEX", "AFTER", "trajectory_metrics"]

_LAYOUT = StateLayout(tuple(MODES))   # the plant's coordinates at Table 1's modes (docs/conventions.md)
COORDS = tuple(_LAYOUT.names()[:_LAYOUT.n_q])    # the tracked coordinates: base, joint 1, joint 2 (q0, q1, q2)
FLEX = tuple(_LAYOUT.names()[_LAYOUT.n_q:])      # modal coordinates (Eq. 2) and the base spring (xi1_1 .. chi)
AFTER = 4.0          # s: the paper gives the flexible amplitudes after 4 s (Figs. 9-13)
_EPS = 1e-9          # s: sample times within this of a window's end belong to it


def _rms(x) -> Optional[float]:
    return float(np.sqrt(np.mean(np.square(x)))) if x is not None and x.size else None


def _peak(x) -> Optional[float]:
    return float(np.max(np.abs(x))) if x is not None and x.size else None


def _reversals_per_s(x, t) -> Optional[float]:
    """Sign changes of x per second over the samples t (exact zeros skipped: a torque inside the
    dead band is 0 and is no reversal); at most one per sample interval is seen, so a recording
    every 1 ms resolves up to 1000 reversals per second."""
    if x is None or x.size < 2 or t[-1] <= t[0]:
        return None
    s = np.sign(x[x != 0])
    return float(np.count_nonzero(s[1:] != s[:-1]) / (t[-1] - t[0]))


def trajectory_metrics(t: np.ndarray, window: Tuple[float, float], error: Sequence[Optional[np.ndarray]],
                       flex: Mapping[str, Optional[np.ndarray]],
                       torques: Mapping[str, Sequence[Optional[np.ndarray]]],
                       balance: Optional[np.ndarray] = None) -> dict:
    """The metrics of one run sampled at times `t` (module docstring).

    Parameters
    ----------
    t : ndarray, shape (n,)
        The sample times, s.
    window : (float, float)
        [t0, t1], s: the window of the error, residual and windowed torque metrics. They are None
        when the run did not reach t1 (a run that stopped early), or no sample lies in it.
    error : sequence of ndarray or None
        e_i = q_i - q_d,i per coordinate (COORDS order), rad; None for a coordinate not recorded.
    flex : mapping of str to ndarray or None
        Each flexible coordinate by name (FLEX), m; None if not recorded.
    torques : mapping of str to sequence of ndarray or None
        Torques by kind ("tau" the applied one, "tau_c" the slow command, "tau_f" the fast one),
        each a sequence of channels, N m; None for a channel not recorded. The cancelled
        fraction needs "tau_c" and "tau_f".
    balance : ndarray, optional
        E(t) - E(0) - W(t), J (W the actuators' work): its max |.| is the energy residual.

    Returns
    -------
    dict
        ``t_end`` (s), ``e_max`` and ``e_rms`` (lists per coordinate), ``flex`` ({name: {peak,
        t_peak, after4, residual}} or None per name), ``torque`` ({kind: {rms, rms_window, peak,
        reversals_per_s (over the window)}}, lists per channel), ``cancel`` (per channel:
        -mean(tau_f tau_c) / mean(tau_c^2) over the window) and ``energy_residual`` (None
        without `balance`). Absent values are None.
    """
    t = np.asarray(t, float)
    t0, t1 = window
    covered = t.size > 0 and t[-1] >= t1 - _EPS
    sel = (t >= t0 - _EPS) & (t <= t1 + _EPS) if covered else np.zeros(t.shape, bool)
    in_window = bool(sel.any())
    e_max = [_peak(e[sel]) if e is not None and in_window else None for e in error]
    e_rms = [_rms(e[sel]) if e is not None and in_window else None for e in error]
    after = t >= AFTER - _EPS
    out_flex = {}
    for name, x in flex.items():
        if x is None or not t.size:
            out_flex[name] = None
            continue
        k = int(np.argmax(np.abs(x)))
        out_flex[name] = {"peak": float(abs(x[k])), "t_peak": float(t[k]),
                          "after4": _peak(x[after]) if after.any() else None,
                          "residual": _peak(x[sel]) if in_window else None}
    out_torque = {kind: {"rms": [_rms(c) for c in chans],
                         "rms_window": [_rms(c[sel]) if c is not None and in_window else None for c in chans],
                         "peak": [_peak(c) for c in chans],
                         "reversals_per_s": [_reversals_per_s(c[sel], t[sel]) if c is not None and in_window else None
                                             for c in chans]}
                  for kind, chans in torques.items()}
    cancel = []
    for tc, tf in zip(torques.get("tau_c", ()), torques.get("tau_f", ())):
        if tc is None or tf is None or not in_window or not np.any(tc[sel]):
            cancel.append(None)
        else:
            cancel.append(float(-np.mean(tf[sel] * tc[sel]) / np.mean(tc[sel] ** 2)))
    return {"t_end": float(t[-1]) if t.size else None, "e_max": e_max, "e_rms": e_rms, "flex": out_flex,
            "torque": out_torque, "cancel": cancel,
            "energy_residual": _peak(balance) if balance is not None else None}
