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
from dataclasses import dataclass, replace
from typing import Dict, Mapping, Optional, Sequence, Union

import numpy as np

from controllers import chosen_values as cv
from controllers.dead_zone import ARRANGEMENTS, DeadZoneParameters, actuator_output
from controllers.dsc import SlowController, SlowControllerParameters, evenly_spaced_centres, nominal_plant_parameters
from controllers.lqr import DESIGNS, FastController, FastControllerParameters
from controllers.reference import PROFILES, Reference, ReferenceParameters
from plant import table1
from plant.integrator import SUBSTEP_FRACTION, PlantIntegrator
from plant.model import SpaceRobotModel
from plant.parameters import PlantParameters, StateLayout

ALGORITHMS = ("gauss-seidel", "jacobi")
# The master's execution order for the shipped systems (non-feedthrough FMUs first in component
# order, then the feedthrough chain); tests check it against CoSimulation.order.
ORDER = ("reference", "plant", "slow_controller", "fast_controller", "actuator")
FD_REL = 1e-5

Overrides = Union[None, Mapping[str, Mapping[str, object]], Sequence[str]]


# ----------------------------------------------------------------------------------- mapping
@dataclass
class Components:
    """The pure models of one scenario, configured as the FMUs configure them."""

    plant: SpaceRobotModel
    integrator: PlantIntegrator
    slow: SlowController
    fast: FastController
    dead_zone: DeadZoneParameters
    reference: Reference
    parameters: Dict[str, Dict[str, object]]

    @property
    def layout(self) -> StateLayout:
        return self.plant.layout


def _merge(scenario_name: str, overrides: Overrides) -> Dict[str, Dict[str, object]]:
    from .scenarios import SCENARIOS
    if scenario_name not in SCENARIOS:
        raise KeyError(f"unknown scenario {scenario_name!r}; shipped: {', '.join(SCENARIOS)}")
    params = {k: dict(v) for k, v in SCENARIOS[scenario_name].parameters.items()}
    if overrides:
        if isinstance(overrides, Mapping):
            for inst, d in overrides.items():
                params.setdefault(inst, {}).update(d)
        else:   # ["instance.variable=value", ...] as the CLI and SystemSpec.override take them
            for a in overrides:
                key, value = a.split("=", 1)
                inst, var = key.split(".", 1)
                v = value.strip().lower()
                params.setdefault(inst, {})[var] = True if v == "true" else False if v == "false" else float(value)
    return params


def pure_components(scenario_name: str, overrides: Overrides = None) -> Components:
    """Map a scenario's FMU parameters (orchestrator/scenarios.SCENARIOS[name].parameters, then
    `overrides`: {instance: {variable: value}} or ["instance.variable=value"]) onto the pure
    models, exactly as each FMU's `_build` does (fmus/*_fmu.py). An unknown parameter raises
    KeyError: nothing is silently ignored."""
    params = _merge(scenario_name, overrides)
    unknown = set(params) - set(ORDER)
    if unknown:
        raise KeyError(f"unknown instances {sorted(unknown)}")
    modes = table1.MODES
    lay = StateLayout(modes)
    n = len(modes)
    n1 = lay.n_q

    def take(inst, allowed):
        p = dict(params.get(inst, {}))
        bad = [k for k in p if k not in allowed]
        if bad:
            raise KeyError(f"{inst}: parameters {bad} are not mapped by orchestrator/stability.py")
        return p

    # --- plant (fmus/plant_fmu.py)
    d = PlantParameters.for_structure(modes)
    flex = lay.names()[n1:]
    start_names = [f"{nm}_start" for nm in lay.names()] + [f"d{nm}_start" for nm in lay.names()]
    plant_names = (["l0", "m0", "J0", "k_chi", "substep_fraction", "deflection_limit"]
                   + [f"{f}{i}" for f in ("l", "rho", "EI", "hub_mass", "hub_inertia") for i in range(1, n + 1)]
                   + [f"zeta_{s}" for s in flex] + start_names)
    pp = take("plant", plant_names)
    g = lambda k, dflt: float(pp.get(k, dflt))
    per = lambda f, dflt: tuple(g(f"{f}{i}", dflt[i - 1]) for i in range(1, n + 1))
    plant_params = PlantParameters(
        l0=g("l0", d.l0), lengths=per("l", d.lengths), m0=g("m0", d.m0), J0=g("J0", d.J0), rho=per("rho", d.rho),
        EI=per("EI", d.EI), k_chi=g("k_chi", d.k_chi), modes=modes, hub_mass=per("hub_mass", (0.0,) * n),
        hub_inertia=per("hub_inertia", (0.0,) * n),
        modal_damping=tuple(g(f"zeta_{s}", 0.0) for s in flex))
    model = SpaceRobotModel(plant_params)
    x_ref = np.zeros(lay.n)
    for k in range(n1):
        x_ref[k] = g(f"q{k}_start", table1.Q_INITIAL[k])
    integrator = PlantIntegrator(model, x_ref=x_ref, substep_fraction=g("substep_fraction", SUBSTEP_FRACTION))

    # --- slow controller (fmus/slow_controller_fmu.py)
    ds = SlowControllerParameters()
    sp = take("slow_controller", ["c1", "c2", "eta2", "beta1", "beta2", "lambda1", "lambda2", "n_rules",
                                  "use_approximator", "fuzzy_centre_min", "fuzzy_centre_max", "fuzzy_width",
                                  "nominal_mass_factor", "nominal_inertia_factor"])
    true = PlantParameters.for_structure(modes)          # the FMU's nominal model ignores plant overrides
    mf = float(sp.get("nominal_mass_factor", cv.NOMINAL_MASS_FACTOR))
    jf = float(sp.get("nominal_inertia_factor", cv.NOMINAL_INERTIA_FACTOR))
    nominal = nominal_plant_parameters(true, mf, jf)
    n_rules = int(sp.get("n_rules", ds.n_rules))
    centres = evenly_spaced_centres(n_rules, float(sp.get("fuzzy_centre_min", cv.FUZZY_CENTRE_RANGE[0])),
                                    float(sp.get("fuzzy_centre_max", cv.FUZZY_CENTRE_RANGE[1])))
    slow = SlowController(SlowControllerParameters(
        c1=float(sp.get("c1", ds.c1)), c2=float(sp.get("c2", ds.c2)), eta2=float(sp.get("eta2", ds.eta2)),
        beta1=float(sp.get("beta1", ds.beta1)), beta2=float(sp.get("beta2", ds.beta2[0])),
        lambda1=float(sp.get("lambda1", ds.lambda1)), lambda2=float(sp.get("lambda2", ds.lambda2)),
        n_rules=n_rules, fuzzy_centres=centres, fuzzy_widths=float(sp.get("fuzzy_width", cv.FUZZY_WIDTH)),
        use_approximator=bool(sp.get("use_approximator", True)), nominal_plant=nominal))

    # --- fast controller (fmus/fast_controller_fmu.py)
    df = FastControllerParameters()
    fp = take("fast_controller", ["Q", "R", "design", "sample_period", "reschedule_interval"]
              + [f"q_design{i}" for i in range(n1)])
    design = int(fp.get("design", DESIGNS.index(df.design)))
    fast = FastController(FastControllerParameters(
        Q=float(fp.get("Q", df.Q)), R=float(fp.get("R", df.R)), design=DESIGNS[design],
        sample_period=float(fp.get("sample_period", df.sample_period)),
        reschedule_interval=float(fp.get("reschedule_interval", df.reschedule_interval)),
        nominal_plant=PlantParameters.for_structure(modes)),
        q_design=[float(fp.get(f"q_design{i}", table1.Q_DESIRED[i])) for i in range(n1)])

    # --- actuator (fmus/dead_zone_fmu.py)
    dd = DeadZoneParameters(n_joints=n1 - 1)
    ap = take("actuator", [f"{f}{j}" for f in ("b_l", "b_r", "m_l", "m_r") for j in range(1, n1)] + ["arrangement"])
    getj = lambda f, dflt: tuple(float(ap.get(f"{f}{j}", dflt[j - 1])) for j in range(1, n1))
    dead_zone = DeadZoneParameters(b_l=getj("b_l", dd.b_l), b_r=getj("b_r", dd.b_r), m_l=getj("m_l", dd.m_l),
                                   m_r=getj("m_r", dd.m_r),
                                   arrangement=ARRANGEMENTS[int(ap.get("arrangement", ARRANGEMENTS.index(dd.arrangement)))],
                                   n_joints=n1 - 1)

    # --- reference (fmus/reference_fmu.py)
    dr = ReferenceParameters()
    rp = take("reference", [f"q_desired{i}" for i in range(n1)] + [f"q_start{i}" for i in range(n1)]
              + ["profile", "duration"])
    reference = Reference(ReferenceParameters(
        q_desired=tuple(float(rp.get(f"q_desired{i}", dr.q_desired[i])) for i in range(n1)),
        q_start=tuple(float(rp.get(f"q_start{i}", dr.q_start[i])) for i in range(n1)),
        profile=PROFILES[int(rp.get("profile", PROFILES.index(dr.profile)))],
        duration=float(rp.get("duration", dr.duration))))
    return Components(model, integrator, slow, fast, dead_zone, reference, params)


# ------------------------------------------------------------------------ the sampled loop
def linear_actuator(tau_c, tau_f, p: DeadZoneParameters, slopes) -> np.ndarray:
    """actuator_output (Eqs. 19-22) with D(tau) replaced by slopes * tau on the joints."""
    tau_c = np.asarray(tau_c, float)
    tau_f = np.asarray(tau_f, float)
    out = np.empty(tau_c.shape[0])
    if p.arrangement == "slow_command":
        out[0] = tau_c[0]
        out[1:] = slopes * tau_c[1:]
        out += tau_f
    else:
        s = tau_c + tau_f
        out[0] = s[0]
        out[1:] = slopes * s[1:]
    return out


class SampledLoop:
    """The one-step map F_h of the co-simulated closed loop (module docstring), on a flat
    state vector, and its equilibrium."""

    def __init__(self, comps: Components, h: float, algorithm: str = "gauss-seidel", slopes=None,
                 dead_zone: bool = False):
        if algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm={algorithm!r}: must be one of {ALGORITHMS}")
        self.c, self.h, self.algorithm = comps, float(h), algorithm
        self.dead_zone = dead_zone          # True: the real D (actuator_output), to replay a run
        lay = comps.layout
        self.N, self.n1 = lay.n, lay.n_q
        self.slopes = np.asarray(comps.dead_zone.m_r if slopes is None else slopes, float)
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
        """The master's state at t_0 for the plant's start values (q{i}_start, .., as
        parameters), to replay a run (constant reference profile only). Every FMU input starts
        chain is resolved at t_0 in both algorithms, and the slow controller initializes
        v2d(0) = v2~(0) from q(0), q'(0) (Eq. 26). Jacobi's held inputs are set to the t_0 values,
        so that its first step (which reads outputs from them) applies the chain's t_0 values."""
        lay, p = self.c.layout, self.c.parameters.get("plant", {})
        names = lay.names()
        y0 = np.array([float(p.get(f"{nm}_start", table1.Q_INITIAL[k] if k < self.n1 else 0.0))
                       for k, nm in enumerate(names)]
                      + [float(p.get(f"d{nm}_start", 0.0)) for nm in names])
        z = np.zeros(self.n)
        z[self.slices["y"]] = y0
        N, n1 = self.N, self.n1
        q, dq = y0[:n1], y0[N:N + n1]
        xs = self.c.slow.initial_state(q, dq, self.qd, self.dqd)
        z[self.slices["xs"]] = xs[: self.n_s]
        if self.algorithm == "jacobi":
            tau_c = self.c.slow.output(xs, q, dq, self.qd, self.dqd)
            tau_f = self._fast(y0, tau_c)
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

    def _actuator(self, tau_c, tau_f):
        if self.dead_zone:
            return actuator_output(tau_c, tau_f, self.c.dead_zone)
        return linear_actuator(tau_c, tau_f, self.c.dead_zone, self.slopes)

    def _fast(self, y, tau_c):
        N, n1 = self.N, self.n1
        return self.c.fast.output(y[:n1], y[N:N + n1], y[n1:N], y[N + n1:], tau_c)

    def step(self, z: np.ndarray) -> np.ndarray:
        """z_{k+1} = F_h(z_k)."""
        c, h, N, n1 = self.c, self.h, self.N, self.n1
        S = self.slices
        y = z[S["y"]]
        xs = self._slow_state(z[S["xs"]])
        qd, dqd = self.qd, self.dqd
        out = np.empty(self.n)
        if self.algorithm == "gauss-seidel":
            q, dq = y[:n1], y[N:N + n1]
            tau_c = c.slow.output(xs, q, dq, qd, dqd)
            tau_f = self._fast(y, tau_c)
            tau = self._actuator(tau_c, tau_f)
            out[S["y"]] = c.integrator.step(y, tau, h)
            out[S["xs"]] = c.slow.update(xs, q, dq, qd, dqd, h)[: self.n_s]
        else:
            us, uf, ua = z[S["us"]], z[S["uf"]], z[S["ua"]]
            tau_c = c.slow.output(xs, us[:n1], us[n1:2 * n1], us[2 * n1:3 * n1], us[3 * n1:])   # inputs of t_{k-1}
            tau_f = self._fast(uf[:2 * N], uf[2 * N:])
            tau = self._actuator(ua[:n1], ua[n1:])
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
    model, slow = comps.plant, comps.slow
    qd, dqd = loop.qd, loop.dqd
    poles = []
    for slopes in _slope_sets(comps.dead_zone):
        def rhs(z):
            y, xs = z[:2 * N], loop._slow_state(z[2 * N:])
            q, dq = y[:n1], y[N:N + n1]
            tau_c = slow.output(xs, q, dq, qd, dqd)
            tau = linear_actuator(tau_c, loop._fast(y, tau_c), comps.dead_zone, slopes)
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
    from .scenarios import SCENARIOS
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
    from .scenarios import SCENARIOS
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
