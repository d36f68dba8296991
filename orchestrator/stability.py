"""Stable communication steps, measured on the sampled-data closed loop.

The closed loop that the master (orchestrator/master.py) runs is rebuilt in-process from the
PURE models the FMUs wrap, with the same code (PlantIntegrator.step for Eq. 8 with tau held,
SlowController.output/update for Eqs. 24-36, FastController.output for Eqs. 14, 16, 57,
actuator_output for Eqs. 19-22, Reference), sequenced as the master sequences them. Its
one-step map z_{k+1} = F_h(z_k) is linearized about the set-point equilibrium and the spectral
radius rho(h) of dF_h/dz decides stability; the largest stable step is found by a log-grid scan
followed by bisection on log h.

The sampled loop, as master.py sequences it (execution order reference, plant,
slow_controller, fast_controller, actuator; `ORDER`):

Gauss-Seidel. At t_k the outputs without feedthrough (reference, plant state) are read, the
algebraic chain slow -> fast -> actuator is evaluated in that order with no delay, the plant's
input is set last, then every FMU steps:

    tau_c,k = S_out(x_s,k, q_k, q'_k, q_d, q_d')            (Eq. 34)
    tau_f,k = F_out(q_k, q'_k, delta_k, delta'_k, tau_c,k)  (Eq. 57 with z_bar of Eq. 14)
    tau_k   = D(tau_c,k, tau_f,k)                            (Eq. 21, arrangement)
    y_k+1   = Plant_h(y_k, tau_k),  x_s,k+1 = S_upd(x_s,k, q_k, q'_k, q_d, q_d', h)
    state z = [y, x_s]

Jacobi. Every output is read first (a feedthrough FMU computes it from its state at t_k and
the inputs set at t_k-1), then every input is set: each feedthrough link is delayed one step,
and the held inputs are extra states (at t_0 the master resolves the chain as Gauss-Seidel
does, which `initial_state` reproduces):

    tau_c = S_out(x_s,k, u_s,k-1),  tau_f = F_out(u_f,k-1),  tau = D(u_a,k-1)
    u_s,k = [q_k, q'_k, q_d, q_d'],  u_f,k = [y_k, tau_c],  u_a,k = [tau_c, tau_f]
    y_k+1 = Plant_h(y_k, tau),  x_s,k+1 = S_upd(x_s,k, u_s,k, h)
    state z = [y, x_s, u_s, u_f, u_a]

Equilibrium: q = q_d (Table 1), q' = 0, xi = chi = 0 and their rates 0, v2d = 0, W = 0, mu = 0,
all held torques 0: every component maps it to itself (tau_c = 0 since s1 = s2 = 0 and
h_ss v2d = 0; z_bar(q_d, 0, 0) = 0 so tau_f = 0; K x = 0). Without the approximator
(DSC-woAFA) W and mu are frozen at zero by S_upd and are not states (they would add
eigenvalues exactly 1 that say nothing about the loop).

Dead zone. At tau = 0 the joint torques sit inside the dead band, where D is flat: the joint
channels are open, no joint feedback acts, and a loop that is not closed cannot be
destabilized by the sampling (the base channel has no dead zone and its loop is analysed in the
same linearization). The analysis replaces D by its slope, D(tau) = m tau (m = m_r, and m_l
when different; the larger rho is reported): the loop outside the dead band, which is where
the sampling can make it diverge.

Finite differences: central, dF/dz_i ~ (F(z* + d_i e_i) - F(z* - d_i e_i)) / (2 d_i) with
d_i = FD_REL * scale_i and scale_i the characteristic size of coordinate i (`_scales`: 0.1 rad
for angles, 1 rad/s for rates, 1e-2 m and 1 m/s for the modal coordinates and the spring, 1 for
v2d, W, mu, 10 N m for held torques). The map is smooth once D is linearized; the step 1e-5 of
those scales keeps the truncation error (~d^2) and the round-off (~1e-16 |z*| / d, z* holds
angles of order 1) near 1e-10 in the Jacobian entries, far below the margins 1 - rho that
matter (the slowest modes are the W, mu leakages, rho = exp(-0.01 h)); `fd_check` measures
the effect of halving d.

Scenario parameters hold at every analysed step: the practical scenario's discrete LQR stays
designed for its sample_period (1 ms) when another step is analysed, as it would in a run.

Continuous-time poles (`continuous_poles`): the same linearization of the continuous closed
loop (the monolithic loop of orchestrator/monolithic.py: Eq. 8, Eqs. 26, 35, 36, tau_c and
tau_f evaluated continuously), for context. The paper's continuous LQR puts its fast
subsystem's pole near -7,900 rad/s (eig(A - B K)/eps = -7,941 rad/s); in the whole loop the
fastest pole is a real velocity mode of joint 2 and the cantilever's first mode at
-3.28e4 rad/s, and the Gauss-Seidel limit is its forward-Euler bound 2/|lambda| = 6.10e-5 s
(tested): the torque held over a step integrates that velocity feedback explicitly.
"""
from __future__ import annotations

import argparse
import math
from typing import Optional, Sequence

import numpy as np

from controllers.dead_zone import DeadZoneParameters, actuator_output

from . import loop as closed_loop
from .loop import Components
from .master import ALGORITHMS
from .scenarios import SCENARIOS

# The master's execution order for the shipped systems (non-feedthrough FMUs first in component
# order, then the feedthrough chain); tests check it against CoSimulation.order.
ORDER = ("reference", "plant", "slow_controller", "fast_controller", "actuator")
FD_REL = 1e-5

Overrides = Optional[Sequence[str]]      # ["instance.variable=value", ...] as --set takes them


def pure_components(scenario_name: str, overrides: Overrides = None) -> Components:
    """The pure models of a shipped scenario with `overrides` applied, configured exactly as its
    FMUs configure them (orchestrator/loop.py: the same parameter tables and model builders).
    An unknown instance or parameter is an error naming it: nothing is silently ignored."""
    return closed_loop.components(closed_loop.scenario_parameters(scenario_name, overrides))


# ------------------------------------------------------------------------ the sampled loop
def linear_actuator(p: DeadZoneParameters, slopes):
    """The actuator of Eqs. 13, 21 with D(tau) replaced by slopes * tau on the joints (the loop
    outside the dead band)."""
    slopes = np.asarray(slopes, float)
    return lambda tau_c, tau_f: actuator_output(tau_c, tau_f, p, D=lambda t: slopes * t)


class SampledLoop:
    """The one-step map F_h of the co-simulated closed loop (module docstring), on a flat
    state vector, and its equilibrium. The stages are orchestrator/loop.py's."""

    def __init__(self, comps: Components, h: float, algorithm: str = "gauss-seidel", slopes=None,
                 dead_zone: bool = False):
        if algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm={algorithm!r}: must be one of {ALGORITHMS}")
        self.c, self.h, self.algorithm = comps, float(h), algorithm
        self.dead_zone = dead_zone          # True: the real D (actuator_output), to replay a run
        lay = comps.layout
        self.N, self.n1 = lay.n, lay.n_q
        self.slopes = np.asarray(comps.dead_zone.m_r if slopes is None else slopes, float)
        self.actuator = (closed_loop.dead_zone_actuator(comps) if dead_zone
                         else linear_actuator(comps.dead_zone, self.slopes))
        self.full_slow = comps.slow.params.use_approximator
        self.n_s = comps.slow.n_state if self.full_slow else self.n1
        qd, dqd, _ = comps.reference.at(1e9)      # the final set-point (constant after any profile)
        self.qd, self.dqd = qd, dqd
        N, n1 = self.N, self.n1
        blocks = [("y", 2 * N), ("xs", self.n_s)]
        if algorithm == "jacobi":
            blocks += [("us", 4 * n1), ("uf", 2 * N + n1), ("ua", 2 * n1)]
        self.slices, k = {}, 0
        for name, size in blocks:
            self.slices[name] = slice(k, k + size)
            k += size
        self.n = k

    # ---- state helpers
    def equilibrium(self) -> np.ndarray:
        z = np.zeros(self.n)
        z[self.slices["y"]][: self.n1] = self.qd
        if "uf" in self.slices:
            z[self.slices["uf"]][: self.n1] = self.qd
            z[self.slices["us"]][: self.n1] = self.qd
            z[self.slices["us"]][2 * self.n1:3 * self.n1] = self.qd
        return z

    def initial_state(self) -> np.ndarray:
        """The master's state at t_0 for the plant's start values, to replay a run (constant
        reference profile only). The chain is resolved at t_0 in both algorithms, and the slow
        controller initializes v2d(0) = v2~(0) from q(0), q'(0) (Eq. 26). Jacobi's held inputs are
        set to the t_0 values, so that its first step (which reads outputs from them) applies the
        chain's t_0 values."""
        y0 = self.c.plant.y0
        z = np.zeros(self.n)
        z[self.slices["y"]] = y0
        N, n1 = self.N, self.n1
        q, dq = y0[:n1], y0[N:N + n1]
        xs = self.c.slow.initial_state(q, dq, self.qd, self.dqd)
        z[self.slices["xs"]] = xs[: self.n_s]
        if self.algorithm == "jacobi":
            tau_c, tau_f, _ = closed_loop.chain(self.c, xs, y0, self.qd, self.dqd, self.actuator)
            z[self.slices["us"]] = np.r_[q, dq, self.qd, self.dqd]
            z[self.slices["uf"]] = np.r_[y0, tau_c]
            z[self.slices["ua"]] = np.r_[tau_c, tau_f]
        return z

    def scales(self) -> np.ndarray:
        N, n1 = self.N, self.n1
        s = np.ones(self.n)
        y = np.r_[np.full(n1, 0.1), np.full(N - n1, 1e-2), np.ones(n1), np.ones(N - n1)]
        s[self.slices["y"]] = y
        if "us" in self.slices:
            s[self.slices["us"]] = np.r_[np.full(n1, 0.1), np.ones(n1), np.full(n1, 0.1), np.ones(n1)]
            s[self.slices["uf"]] = np.r_[y, np.full(n1, 10.0)]
            s[self.slices["ua"]] = 10.0
        return s

    def _slow_state(self, xs):
        if self.full_slow:
            return xs
        full = np.zeros(self.c.slow.n_state)
        full[: self.n1] = xs
        return full

    def step(self, z: np.ndarray) -> np.ndarray:
        """z_{k+1} = F_h(z_k)."""
        c, h, N, n1 = self.c, self.h, self.N, self.n1
        S = self.slices
        y = z[S["y"]]
        xs = self._slow_state(z[S["xs"]])
        qd, dqd = self.qd, self.dqd
        out = np.empty(self.n)
        if self.algorithm == "gauss-seidel":
            y_next, xs_next, _ = closed_loop.gauss_seidel_step(c, y, xs, qd, dqd, h, self.actuator)
            out[S["y"]] = y_next
            out[S["xs"]] = xs_next[: self.n_s]
        else:
            us, uf, ua = z[S["us"]], z[S["uf"]], z[S["ua"]]
            tau_c = closed_loop.slow_command(c, xs, us[:n1], us[n1:2 * n1], us[2 * n1:3 * n1], us[3 * n1:])   # inputs of t_{k-1}
            tau_f = closed_loop.fast_command(c, uf[:2 * N], uf[2 * N:])
            tau = self.actuator(ua[:n1], ua[n1:])
            q, dq = y[:n1], y[N:N + n1]
            out[S["y"]] = c.integrator.step(y, tau, h)
            out[S["xs"]] = c.slow.update(xs, q, dq, qd, dqd, h)[: self.n_s]   # inputs set at t_k
            out[S["us"]] = np.r_[q, dq, qd, dqd]
            out[S["uf"]] = np.r_[y, tau_c]
            out[S["ua"]] = np.r_[tau_c, tau_f]
        return out


def jacobian(f, z0: np.ndarray, scales: np.ndarray, rel: float = FD_REL) -> np.ndarray:
    """Central finite-difference Jacobian of f at z0, step rel * scales[i] on coordinate i."""
    n = z0.size
    J = np.empty((f(z0).size, n))
    for i in range(n):
        d = rel * scales[i]
        zp = z0.copy(); zp[i] += d
        zm = z0.copy(); zm[i] -= d
        J[:, i] = (f(zp) - f(zm)) / (2 * d)
    return J


def _slope_sets(dz: DeadZoneParameters):
    sets = [np.array(dz.m_r)]
    if not np.allclose(dz.m_l, dz.m_r):
        sets.append(np.array(dz.m_l))
    return sets


def spectral_radius(scenario_name: str, h: float, algorithm: str = "gauss-seidel", overrides: Overrides = None,
                    *, comps: Optional[Components] = None,
                    rel: float = FD_REL) -> float:
    """rho(dF_h/dz) at the set-point equilibrium for communication step h (module docstring);
    the larger over the dead zone's right and left slopes."""
    comps = pure_components(scenario_name, overrides) if comps is None else comps
    rho = 0.0
    for slopes in _slope_sets(comps.dead_zone):
        loop = SampledLoop(comps, h, algorithm, slopes)
        with np.errstate(all="ignore"):
            J = jacobian(loop.step, loop.equilibrium(), loop.scales(), rel)
        rho = max(rho, float(np.max(np.abs(np.linalg.eigvals(J)))))
    return rho


def stable_step(scenario_name: str, algorithm: str = "gauss-seidel", overrides: Overrides = None,
                h_min: float = 1e-6, h_max: float = 1e-2, *, rtol: float = 2e-3, per_decade: int = 6,
                comps: Optional[Components] = None) -> dict:
    """Largest stable communication step: rho(h) is scanned on a log grid (`per_decade` points
    per decade) from h_min up to the first unstable point, then bisected on log h between the
    last stable and that point until hi/lo < 1 + rtol. Returns step (= the stable end lo of the
    bracket), rho_below = rho(lo) < 1, rho_above = rho(hi) > 1, bracket (lo, hi). If rho < 1
    over the whole grid, step = h_max and rho_above / bracket[1] are None; if rho(h_min) >= 1,
    step is 0."""
    comps = pure_components(scenario_name, overrides) if comps is None else comps
    rho = lambda h: spectral_radius(scenario_name, h, algorithm, comps=comps)
    n = max(2, int(math.ceil(per_decade * math.log10(h_max / h_min))) + 1)
    grid = np.geomspace(h_min, h_max, n)
    lo = r_lo = None
    hi = r_hi = None
    for h in grid:
        r = rho(h)
        if r < 1.0:
            lo, r_lo = h, r
        else:
            hi, r_hi = h, r
            break
    if lo is None:
        return dict(step=0.0, rho_below=None, rho_above=r_hi, bracket=(0.0, h_min), algorithm=algorithm)
    if hi is None:
        return dict(step=h_max, rho_below=r_lo, rho_above=None, bracket=(h_max, None), algorithm=algorithm)
    while hi / lo > 1 + rtol:
        mid = math.sqrt(lo * hi)
        r = rho(mid)
        if r < 1.0:
            lo, r_lo = mid, r
        else:
            hi, r_hi = mid, r
    return dict(step=lo, rho_below=r_lo, rho_above=r_hi, bracket=(lo, hi), algorithm=algorithm)


# -------------------------------------------------------------------- continuous-time poles
def continuous_poles(scenario_name: str, overrides: Overrides = None, *, comps: Optional[Components] = None,
                     rel: float = FD_REL) -> np.ndarray:
    """Eigenvalues (rad/s) of the continuous closed loop (Eq. 8, Eqs. 26/35/36, tau_c of Eq. 34,
    tau_f of Eq. 57, D replaced by its slope) linearized at the set-point, sorted by |lambda|
    descending."""
    comps = pure_components(scenario_name, overrides) if comps is None else comps
    loop = SampledLoop(comps, 1.0, "gauss-seidel")
    N, n1, n_s = loop.N, loop.n1, loop.n_s
    model, slow = comps.model, comps.slow
    qd, dqd = loop.qd, loop.dqd
    poles = []
    for slopes in _slope_sets(comps.dead_zone):
        actuator = linear_actuator(comps.dead_zone, slopes)

        def rhs(z):
            y, xs = z[:2 * N], loop._slow_state(z[2 * N:])
            q, dq = y[:n1], y[N:N + n1]
            _, _, tau = closed_loop.chain(comps, xs, y, qd, dqd, actuator)
            return np.r_[y[N:], model.accelerations(y[:N], y[N:], tau), slow.derivatives(xs, q, dq, qd, dqd)[:n_s]]
        z0 = loop.equilibrium()
        poles.append(np.linalg.eigvals(jacobian(rhs, z0, loop.scales(), rel)))
    lam = np.concatenate(poles)
    return lam[np.argsort(-np.abs(lam))]


def fd_check(scenario_name: str, h: float, algorithm: str, overrides: Overrides = None) -> float:
    """|rho(d) - rho(d/2)|: the finite-difference error of rho at step h."""
    comps = pure_components(scenario_name, overrides)
    return abs(spectral_radius(scenario_name, h, algorithm, comps=comps)
               - spectral_radius(scenario_name, h, algorithm, comps=comps, rel=FD_REL / 2))


def analyse(scenario_name: str, overrides: Overrides = None, **kw) -> dict:
    """stable_step for both algorithms, the fastest continuous pole, and rho at the scenario's
    default step."""
    comps = pure_components(scenario_name, overrides)
    out = {"scenario": scenario_name, "default_step": SCENARIOS[scenario_name].step}
    for alg in ALGORITHMS:
        res = stable_step(scenario_name, alg, comps=comps, **kw)
        res["rho_at_default_step"] = spectral_radius(scenario_name, out["default_step"], alg, comps=comps)
        out[alg] = res
    lam = continuous_poles(scenario_name, comps=comps)
    out["fastest_pole"] = complex(lam[0])
    out["slowest_pole"] = complex(lam[np.argmin(np.abs(lam))])
    # The LQR's own closed-loop fast subsystem (Eq. 55 in real time: eig(A - B K) / eps), the
    # pole near -7,900 rad/s for the paper's continuous design.
    f = comps.fast
    mu = np.linalg.eigvals(f.fast_subsystem.A - f.fast_subsystem.B @ f.K) / f.eps
    out["lqr_fast_subsystem_pole"] = complex(mu[np.argmax(np.abs(mu))])
    return out


def _fmt(x, f="{:.4g}"):
    return "-" if x is None else f.format(x)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="spacerobot stable-step",
                                 description="largest stable communication step (linearized sampled loop)")
    ap.add_argument("scenarios", nargs="*", help="shipped scenario names (default: all)")
    ap.add_argument("--set", action="append", default=[], help="instance.variable=value override")
    ap.add_argument("--h-min", type=float, default=1e-6)
    ap.add_argument("--h-max", type=float, default=1e-2)
    args = ap.parse_args(argv)
    names = args.scenarios or list(SCENARIOS)
    print(f"{'scenario':18s} {'algorithm':13s} {'stable step s':>13s} {'rho below':>11s} {'rho above':>11s} "
          f"{'bracket s':>22s} {'rho(default)':>11s}  fastest pole rad/s (loop; LQR fast subsystem)")
    for name in names:
        a = analyse(name, args.set or None, h_min=args.h_min, h_max=args.h_max)
        p = a["fastest_pole"]
        for alg in ALGORITHMS:
            r = a[alg]
            br = f"[{_fmt(r['bracket'][0], '{:.4g}')}, {_fmt(r['bracket'][1], '{:.4g}')}]"
            lq = a["lqr_fast_subsystem_pole"]
            print(f"{name:18s} {alg:13s} {r['step']:13.4g} {_fmt(r['rho_below'], '{:.9f}'):>11s} "
                  f"{_fmt(r['rho_above'], '{:.6f}'):>11s} {br:>22s} "
                  f"{r['rho_at_default_step']:11.9f}  {p.real:.4g}{p.imag:+.3g}j; {lq.real:.4g}{lq.imag:+.3g}j"
                  f"  (default step {a['default_step']:g} s)", flush=True)


if __name__ == "__main__":
    main()
