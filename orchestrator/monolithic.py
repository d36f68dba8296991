"""Monolithic continuous-time closed loop: plant (Eq. 8) + slow DSC controller (Eqs. 24-36) +
fast LQR (Eqs. 14, 55-57) + dead-zone actuator (Eqs. 19-22) as ONE ODE, solved with a stiff
`scipy.integrate.solve_ivp` method. This is the setting the paper's equations describe, and
the reference the co-simulations are compared with.

State: y = [x (N), x' (N), slow-controller state, W_in], where W_in = int tau . q' dt is the
work done by the actuators, integrated alongside so that the energy balance
E(t) - E(0) = W_in(t) checks the solution (the plant has no damping by default).
Gain scheduling of the fast controller (reschedule_interval > 0) integrates in segments, the
gain being recomputed between segments (a piecewise-constant gain, as a sampled scheduler).
The right-hand side runs on the compiled kernels (plant/kernel.c, controllers/kernel.c) when
they are available (`MonolithicConfig.compiled`: None = when available, False = numpy only),
the same kernels the FMUs carry; the numpy models stay the reference they are tested against.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy.integrate import solve_ivp

from controllers import compiled as cc
from controllers.dead_zone import DeadZoneParameters
from controllers.dsc import SlowController, SlowControllerParameters
from controllers.lqr import FastController, FastControllerParameters
from controllers.reference import Reference, ReferenceParameters
from plant import table1
from plant.compiled import plant_kernel
from plant.parameters import PlantParameters
from plant.setup import PlantSetup, plant_build

from . import loop as closed_loop


@dataclass
class MonolithicConfig:
    plant: PlantParameters = field(default_factory=PlantParameters)
    slow: SlowControllerParameters = field(default_factory=SlowControllerParameters)
    fast: Optional[FastControllerParameters] = field(default_factory=FastControllerParameters)
    dead_zone: Optional[DeadZoneParameters] = field(default_factory=DeadZoneParameters)
    reference: ReferenceParameters = field(default_factory=ReferenceParameters)
    q0: tuple = table1.Q_INITIAL
    chi0: float = table1.CHI_INITIAL
    t_end: float = table1.STOP_TIME
    method: str = "BDF"          # fastest of Radau, LSODA, BDF here (2 s start: 9 s vs 17-19 s wall)
    rtol: float = 1e-6
    atol: float = 1e-8
    max_step: float = 0.05
    output_interval: float = 0.01
    compiled: Optional[bool] = None     # None: the compiled kernels when available; False: numpy

    @classmethod
    def from_scenario(cls, name: str, overrides=(), **solver) -> "MonolithicConfig":
        """The continuous-time loop of a shipped scenario's models (its FMU parameters and the
        `instance.variable=value` overrides, as `--set` takes them; orchestrator/loop.py)."""
        c = closed_loop.components(closed_loop.scenario_parameters(name, overrides))
        lay = c.layout
        return cls(plant=c.plant.params, slow=c.slow.params, fast=c.fast.params, dead_zone=c.dead_zone,
                   reference=c.reference.params, q0=c.plant.setup.x0[:lay.n_q], chi0=c.plant.setup.x0[lay.chi],
                   **solver)


@dataclass
class MonolithicResult:
    t: np.ndarray
    x: np.ndarray          # (len(t), N)
    v: np.ndarray          # (len(t), N)
    slow_state: np.ndarray
    work: np.ndarray       # int tau . q' dt
    qd: np.ndarray
    tau_c: np.ndarray
    tau_f: np.ndarray
    tau: np.ndarray
    energy: np.ndarray
    wall_time: float
    nfev: int
    success: bool
    message: str
    n_q: int

    @property
    def q(self):
        return self.x[:, : self.n_q]

    @property
    def error(self):
        """e = q - q_d (Eq. 42)."""
        return self.q - self.qd

    @property
    def delta(self):
        return self.x[:, self.n_q:]

    def _max_abs(self, x: np.ndarray, t0: float, t1: float | None) -> np.ndarray:
        t1 = self.t[-1] if t1 is None else t1
        sel = (self.t >= t0 - 1e-12) & (self.t <= t1 + 1e-12)
        return np.max(np.abs(x[sel]), axis=0)

    def max_abs_error(self, t0: float, t1: float | None = None) -> np.ndarray:
        """max |e| per coordinate over t in [t0, t1] (the paper's bounds: table1.SCORE_WINDOW)."""
        return self._max_abs(self.error, t0, t1)

    def max_abs_delta(self, t0: float, t1: float | None = None) -> np.ndarray:
        """max |delta| per flexible coordinate over t in [t0, t1]."""
        return self._max_abs(self.delta, t0, t1)


class ClosedLoop:
    """The closed-loop right-hand side; `torques` gives (tau_c, tau_f, tau) at a state."""

    def __init__(self, cfg: MonolithicConfig):
        self.cfg = cfg
        x0 = [0.0] * (sum(cfg.plant.modes) + cfg.plant.n_links + 2)
        x0[:cfg.plant.n_links + 1] = cfg.q0
        x0[-1] = cfg.chi0
        plant = plant_build(cfg.plant, PlantSetup(x0=tuple(x0), v0=(0.0,) * len(x0)), compiled=False)
        self.model = plant.model
        self.N = self.model.layout.n
        self.n_q = self.model.layout.n_q
        self.slow = SlowController(cfg.slow)
        self.ref = Reference(cfg.reference)
        qd_final = np.array(cfg.reference.q_desired)
        self.fast = FastController(cfg.fast, q_design=qd_final) if cfg.fast is not None else None
        self.components = closed_loop.Components(plant, self.slow, self.fast, cfg.dead_zone, self.ref, {})
        self._actuator = closed_loop.dead_zone_actuator(self.components)
        self.n_slow = self.slow.n_state
        self.n_y = 2 * self.N + self.n_slow + 1
        self._kernels = self._compiled_kernels(cfg.compiled)

    def _compiled_kernels(self, compiled):
        """(plant, slow, fast, dead zone) compiled wrappers, or None for the numpy path."""
        if compiled is False:
            return None
        plant, (lib, why) = plant_kernel(self.model), cc.library()
        if plant is None or lib is None:
            if compiled:
                raise RuntimeError(f"compiled kernels requested but not available: {why}")
            return None
        N, n1 = self.N, self.n_q
        self._u_slow, self._u_fast, self._u_act = np.zeros(4 * n1), np.zeros(2 * N + n1), np.zeros(2 * n1)
        fast = cc.CompiledFastController(self.fast, lib) if self.fast is not None else None
        dz = cc.CompiledDeadZone(self.cfg.dead_zone, lib) if self.cfg.dead_zone is not None else None
        return plant, cc.CompiledSlowController(self.slow, lib), fast, dz

    def set_fast_gain_from_controller(self):
        """After `fast.design_at` (gain scheduling), the compiled copy of the gain follows."""
        if self._kernels is not None and self._kernels[2] is not None:
            self._kernels[2].set_gain(self.fast.K)

    def initial_state(self) -> np.ndarray:
        cfg, N, n1 = self.cfg, self.N, self.n_q
        y = np.zeros(self.n_y)
        y[:n1] = cfg.q0
        y[N - 1] = cfg.chi0
        qd, dqd, _ = self.ref.at(0.0)
        y[2 * N:2 * N + self.n_slow] = self.slow.initial_state(y[:n1], y[N:N + n1], qd, dqd)
        return y

    def torques(self, t, y):
        if self._kernels is not None:
            return self._torques_compiled(t, y)
        N = self.N
        qd, dqd, _ = self.ref.at(t)
        tau_c, tau_f, tau = closed_loop.chain(self.components, y[2 * N:2 * N + self.n_slow], y[:2 * N], qd, dqd,
                                              self._actuator)
        return qd, dqd, tau_c, tau_f, tau

    def _torques_compiled(self, t, y):
        """`torques` on the compiled kernels (the same arithmetic, tested against numpy)."""
        N, n1 = self.N, self.n_q
        _, slow, fast, dz = self._kernels
        qd, dqd, _ = self.ref.at(t)
        us, uf, ua = self._u_slow, self._u_fast, self._u_act
        us[:n1], us[n1:2 * n1], us[2 * n1:3 * n1], us[3 * n1:] = y[:n1], y[N:N + n1], qd, dqd
        s = np.ascontiguousarray(y[2 * N:2 * N + self.n_slow])
        tau_c, tau_f, tau = np.empty(n1), np.zeros(n1), np.empty(n1)
        slow.output(s, us, tau_c)
        if fast is not None:
            uf[:2 * N], uf[2 * N:] = y[:2 * N], tau_c
            if fast.output(uf, tau_f):
                raise np.linalg.LinAlgError(f"M_ss not positive definite at q={y[:n1]!r}")
        if dz is not None:
            ua[:n1], ua[n1:] = tau_c, tau_f
            dz.output(ua, tau)
        else:
            tau[:] = tau_c + tau_f
        return qd, dqd, tau_c, tau_f, tau

    def rhs(self, t, y):
        N, n1 = self.N, self.n_q
        x, v = y[:N], y[N:2 * N]
        s = y[2 * N:2 * N + self.n_slow]
        qd, dqd, tau_c, tau_f, tau = self.torques(t, y)
        dy = np.empty_like(y)
        dy[:N] = v
        if self._kernels is not None:
            dy[N:2 * N] = self._kernels[0].accelerations(x, v, tau)
            ds = np.empty(self.n_slow)
            self._kernels[1].derivatives(np.ascontiguousarray(s), self._u_slow, ds)   # u_slow: set by torques
            dy[2 * N:2 * N + self.n_slow] = ds
        else:
            dy[N:2 * N] = self.model.accelerations(x, v, tau)
            dy[2 * N:2 * N + self.n_slow] = self.slow.derivatives(s, x[:n1], v[:n1], qd, dqd)
        dy[-1] = tau @ v[:n1]
        return dy


def simulate(cfg: MonolithicConfig | None = None) -> MonolithicResult:
    """Integrate the closed loop over [0, cfg.t_end]; outputs every cfg.output_interval."""
    cfg = MonolithicConfig() if cfg is None else cfg
    loop = ClosedLoop(cfg)
    y0 = loop.initial_state()
    n_out = int(round(cfg.t_end / cfg.output_interval))
    t_eval = np.linspace(0.0, cfg.t_end, n_out + 1)
    T = cfg.fast.reschedule_interval if (cfg.fast is not None and cfg.fast.reschedule_interval > 0) else cfg.t_end
    n_seg = max(1, int(np.ceil(cfg.t_end / T - 1e-9)))
    ts, ys = [], []
    nfev, ok, msg = 0, True, ""
    t0w = time.perf_counter()
    t_start = 0.0
    for k in range(n_seg):
        t_stop = min(cfg.t_end, (k + 1) * T)
        if k > 0 and loop.fast is not None:
            loop.fast.design_at(y0[:loop.n_q])
            loop.set_fast_gain_from_controller()
        sel = (t_eval > t_start + 1e-12) & (t_eval <= t_stop + 1e-12) if k else (t_eval <= t_stop + 1e-12)
        te = t_eval[sel]
        with np.errstate(over="ignore"):    # scipy's finite-difference Jacobian grows its factors to inf
            sol = solve_ivp(loop.rhs, (t_start, t_stop), y0, method=cfg.method, t_eval=te,
                            rtol=cfg.rtol, atol=cfg.atol, max_step=cfg.max_step)
        nfev += sol.nfev
        if not sol.success:
            ok, msg = False, sol.message
            if sol.t.size:
                ts.append(sol.t); ys.append(sol.y.T)
            break
        ts.append(sol.t); ys.append(sol.y.T)
        y0 = sol.y[:, -1] if te.size and abs(te[-1] - t_stop) < 1e-12 else _final(sol, loop, t_start, t_stop, y0, cfg)
        t_start = t_stop
    wall = time.perf_counter() - t0w
    t = np.concatenate(ts) if ts else np.zeros(0)
    Y = np.vstack(ys) if ys else np.zeros((0, loop.n_y))
    N, n1 = loop.N, loop.n_q
    qd = np.empty((t.size, n1)); tc = np.empty((t.size, n1)); tf = np.empty((t.size, n1)); tau = np.empty((t.size, n1))
    E = np.empty(t.size)
    # Post-processing with the gain that was active: rebuild scheduling in order.
    if loop.fast is not None and cfg.fast.reschedule_interval > 0:
        loop.fast.design_at(loop.fast.q_design)
        loop.set_fast_gain_from_controller()
    seg = 0
    for i, (ti, yi) in enumerate(zip(t, Y)):
        if loop.fast is not None and cfg.fast.reschedule_interval > 0:
            while ti > (seg + 1) * T + 1e-12:
                seg += 1
                loop.fast.design_at(_state_at(t, Y, seg * T)[:n1])
                loop.set_fast_gain_from_controller()
        qd[i], _, tc[i], tf[i], tau[i] = loop.torques(ti, yi)
        E[i] = loop.model.energy(yi[:N], yi[N:2 * N])
    return MonolithicResult(t=t, x=Y[:, :N], v=Y[:, N:2 * N], slow_state=Y[:, 2 * N:2 * N + loop.n_slow],
                            work=Y[:, -1], qd=qd, tau_c=tc, tau_f=tf, tau=tau, energy=E, wall_time=wall,
                            nfev=nfev, success=ok, message=msg, n_q=n1)


def _state_at(t, Y, ts):
    i = int(np.argmin(np.abs(t - ts)))
    return Y[i]


def _final(sol, loop, t_start, t_stop, y0, cfg):
    """State at the segment end when t_eval did not include it (integrate once more densely)."""
    s = solve_ivp(loop.rhs, (t_start, t_stop), y0, method=cfg.method, rtol=cfg.rtol, atol=cfg.atol,
                  max_step=cfg.max_step)
    return s.y[:, -1]


# ---------------------------------------------------------------------------------------------
# The study of the values the paper leaves out (docs/chosen_values.md): one 20 s run per case.
def study_case(name: str, arrangement: str | None = "joint_command", b=(5.0, 5.0), approximator=True,
               t_end: float = table1.STOP_TIME, **slow_kw) -> dict:
    """One monolithic run; returns the paper's metric max |e| over its window (table1.SCORE_WINDOW) and more."""
    dz = None if arrangement is None else DeadZoneParameters(
        b_l=tuple(-x for x in b), b_r=tuple(b), m_l=(1.0,) * len(b), m_r=(1.0,) * len(b), arrangement=arrangement)
    cfg = MonolithicConfig(slow=SlowControllerParameters(use_approximator=approximator, **slow_kw),
                           dead_zone=dz, t_end=t_end)
    r = simulate(cfg)
    late = r.t >= 15.0
    return dict(name=name, success=r.success, wall=r.wall_time, e18=r.max_abs_error(*table1.SCORE_WINDOW),
                rms15=np.sqrt(np.mean(r.error[late] ** 2, axis=0)), delta18=r.max_abs_delta(*table1.SCORE_WINDOW).max(),
                result=r)


STUDY_CASES = {
    "no dead zone, wAFA": dict(arrangement=None),
    "no dead zone, woAFA": dict(arrangement=None, approximator=False),
    "slow_command +-5, wAFA": dict(arrangement="slow_command"),
    "slow_command +-5, woAFA": dict(arrangement="slow_command", approximator=False),
    "joint_command +-5, wAFA": dict(),
    "joint_command +-5, woAFA": dict(approximator=False),
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=f"monolithic closed-loop runs of the study ({table1.STOP_TIME:g} s each)")
    ap.add_argument("--cases", nargs="*", default=list(STUDY_CASES), help="names from STUDY_CASES")
    args = ap.parse_args(argv)
    np.set_printoptions(precision=2, floatmode="fixed")
    t0, t1 = table1.SCORE_WINDOW
    print(f"{'case':28s} {'wall s':>7s}  max|e| over [{t0:g}, {t1:g}] s (base, joint 1, joint 2) rad")
    for name in args.cases:
        c = study_case(name, **STUDY_CASES[name])
        e = "  ".join(f"{v:.2e}" for v in c["e18"])
        print(f"{name:28s} {c['wall']:7.1f}  {e}   rms[15,{t1:g}] {'  '.join(f'{v:.1e}' for v in c['rms15'])}"
              f"   max|delta| {c['delta18']:.1e}", flush=True)


if __name__ == "__main__":
    main()
