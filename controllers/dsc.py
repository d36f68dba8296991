"""Anti-dead-zone adaptive fuzzy dynamic surface controller of the slow subsystem
(Eqs. 24-27, 29-31, 34-36).

    s1 = v1 - q_d                                   (Eq. 24)
    v2~ = q_d' - c1 s1                              (Eq. 25)
    eta2 v2d' + v2d = v2~,  v2d(0) = v2~(0)         (Eq. 26)
    s2 = v2 - v2d                                   (Eq. 27)
    tau_c = -c2 s2 - s1 - W^T O(A) - mu + h_ss^(v1, v2) v2d + M_ss^(v1) v2d'     (Eq. 34)
    W' = beta1 O(A) s2^T - lambda1 W                (Eq. 35)
    mu' = beta2 s2 - lambda2 mu                     (Eq. 36)

with v1 = q, v2 = q', A = [v1; v2; q_d; q_d'] and M_ss^, h_ss^ the rigid model of a NOMINAL plant
(Eq. 20). The controller state is one flat array [v2d (n+1), W (gamma x (n+1), row-major),
mu (n+1)]. With `use_approximator=False` (the paper's DSC-woAFA) the W and mu terms are off
and their states stay zero.

NOT IN THE PAPER (ours, off by default: `robust_term=False` gives Eq. 34 exactly): a robust
anti-dead-zone term on the joint channels,

    tau_c,j -= k_r tanh(sigma_j / eps),   sigma = c1 s1 - lambda_r v2d' / c1,   j = 1..n

(the base channel has no dead zone), after the robust adaptive dead-zone literature (Wang, Su,
Hong & Hong 2004, Automatica 40: the dead zone D(v) = m v + d(v) as its linear part plus a
remainder |d| <= m max(b_r, -b_l)), with the smooth tanh in place of sign (Polycarpou & Ioannou
1996: 0 <= |s| - s tanh(s/eps) <= 0.2785 eps). k_r = robust_gain bounds the remainder, eps =
robust_width is the boundary layer. The surface sigma is s2 as the sampled loop resolves it:
v2d' = (v2~ - v2d) / eta2 is the DSC filter's rate (Eq. 26), -c1 (q' - q_d') + q_d'' below
1/eta2, so sigma ~ c1 s1 + lambda_r (q' - q_d') there (lambda_r = robust_rate_weight; 1 gives
s2 with a settled filter), while above 1/eta2 sigma ~ (c1 + lambda_r / eta2) s1 has no velocity
in it: the term's slope is a stiffness K, which a held torque integrates stably up to
h ~ sqrt(J_eff / K) (J_eff: the joint's inertia at high frequency), where the same slope on s2,
a velocity gain k_r / eps, allows only h ~ 2 J_eff eps / k_r (< 1 us on the paper's plant). The
term has no state; docs/fidelity.md "A robust anti-dead-zone term" gives the reasoning and
results, docs/chosen_values.md the defaults.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from plant import table1
from plant.fmu_parameters import FmuParameter, ParameterError, ParameterTable, positive
from plant.parameters import PlantParameters, plant_table

from . import chosen_values as cv
from .fuzzy import FuzzyBasis
from .rigid import FastRigidModel


def nominal_plant_parameters(true: PlantParameters | None = None, mass_factor: float = cv.NOMINAL_MASS_FACTOR,
                             inertia_factor: float = cv.NOMINAL_INERTIA_FACTOR) -> PlantParameters:
    """The controller's nominal plant (Eq. 20): the true (default Table 1) plant with its mass
    parameters m0, rho scaled by `mass_factor` and J0 by `inertia_factor` (chosen_values)."""
    true = PlantParameters() if true is None else true
    return replace(true, m0=true.m0 * mass_factor, rho=tuple(r * mass_factor for r in true.rho),
                   J0=true.J0 * inertia_factor)


def evenly_spaced_centres(n_rules: int, lo: float = cv.FUZZY_CENTRE_RANGE[0],
                          hi: float = cv.FUZZY_CENTRE_RANGE[1]) -> tuple:
    """One scalar centre per rule (broadcast over all inputs), evenly over [lo, hi]; one rule
    sits in the middle."""
    return tuple(np.linspace(lo, hi, n_rules)) if n_rules > 1 else ((lo + hi) / 2,)


@dataclass(frozen=True)
class SlowControllerParameters:
    """Gains of Eqs. 25-36 (Table 1), eta2 and the fuzzy rules (chosen_values), the plant the
    controller is for and its nominal-model errors, and the DSC-wAFA / DSC-woAFA switch.
    Validated: errors name the field.

    plant: the controlled plant (default Table 1); the nominal model of Eq. 20 is that plant
    with m0, rho scaled by nominal_mass_factor and J0 by nominal_inertia_factor
    (`nominal_plant`), so a plant parameter changes the controller's model with the plant.
    fuzzy_centres: None puts n_rules scalar centres evenly over [fuzzy_centre_min,
    fuzzy_centre_max]; or explicit centres, shape (n_rules,) or (n_rules, 4 (n + 1)).
    """

    c1: float = table1.C1
    c2: float = table1.C2
    eta2: float = cv.ETA2
    beta1: float = table1.BETA1
    beta2: object = table1.BETA2          # scalar or one value per coordinate (n+1)
    lambda1: float = table1.LAMBDA1
    lambda2: float = table1.LAMBDA2
    n_rules: int = table1.N_RULES
    fuzzy_centre_min: float = cv.FUZZY_CENTRE_RANGE[0]
    fuzzy_centre_max: float = cv.FUZZY_CENTRE_RANGE[1]
    fuzzy_centres: object = None
    fuzzy_widths: object = cv.FUZZY_WIDTH
    use_approximator: bool = True
    plant: Optional[PlantParameters] = None
    nominal_mass_factor: float = cv.NOMINAL_MASS_FACTOR
    nominal_inertia_factor: float = cv.NOMINAL_INERTIA_FACTOR
    robust_term: bool = False             # ours, not the paper's (module docstring)
    robust_gain: float = cv.ROBUST_GAIN
    robust_width: float = cv.ROBUST_WIDTH
    robust_rate_weight: float = cv.ROBUST_RATE_WEIGHT

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)
        for name in ("c1", "c2", "eta2", "beta1", "lambda1", "lambda2", "nominal_mass_factor",
                     "nominal_inertia_factor", "robust_gain", "robust_width", "robust_rate_weight"):
            set_(name, positive(name, getattr(self, name)))
        nr = self.n_rules
        if isinstance(nr, bool) or not isinstance(nr, (int, np.integer)) or nr < 1:
            raise ParameterError("n_rules", nr, "must be an integer >= 1 (Table 1: 5)")
        set_("n_rules", int(nr))
        plant = PlantParameters() if self.plant is None else self.plant
        if not isinstance(plant, PlantParameters):
            raise ParameterError("plant", plant, "must be a PlantParameters")
        set_("plant", plant)
        n1 = plant.n_links + 1
        b2 = self.beta2
        if np.ndim(b2) == 0:
            b2 = (positive("beta2", b2),) * n1
        else:
            b2 = tuple(positive("beta2", v, index=i) for i, v in enumerate(b2))
            if len(b2) != n1:
                raise ParameterError("beta2", self.beta2, f"expected a scalar or {n1} values")
        set_("beta2", b2)
        for name in ("fuzzy_centre_min", "fuzzy_centre_max"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ParameterError(name, v, "must be finite")
            set_(name, v)
        if self.fuzzy_centres is None:
            centres = evenly_spaced_centres(self.n_rules, self.fuzzy_centre_min, self.fuzzy_centre_max)
        else:
            centres = self.fuzzy_centres
        try:
            arr = np.asarray(centres, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ParameterError("fuzzy_centres", centres, "expected numbers") from exc
        if arr.ndim not in (1, 2) or arr.shape[0] != self.n_rules:
            raise ParameterError("fuzzy_centres", text=f"fuzzy_centres shape {arr.shape}: expected ({self.n_rules},) "
                                 f"or ({self.n_rules}, {4 * n1})")
        if arr.ndim == 2 and arr.shape[1] != 4 * n1:
            raise ParameterError("fuzzy_centres", text=f"fuzzy_centres shape {arr.shape}: expected "
                                 f"({self.n_rules}, {4 * n1})")
        if not np.all(np.isfinite(arr)):
            raise ParameterError("fuzzy_centres", centres, "must be finite")
        set_("fuzzy_centres", tuple(map(tuple, arr)) if arr.ndim == 2 else tuple(arr))
        w = np.asarray(self.fuzzy_widths, dtype=float)
        if not (np.all(np.isfinite(w)) and np.all(w > 0)):
            raise ParameterError("fuzzy_widths", self.fuzzy_widths, "must be finite and > 0")
        set_("fuzzy_widths", float(w) if w.ndim == 0 else (tuple(map(tuple, w)) if w.ndim == 2 else tuple(w)))
        set_("use_approximator", bool(self.use_approximator))
        set_("robust_term", bool(self.robust_term))

    @property
    def nominal_plant(self) -> PlantParameters:
        """The nominal model's plant (Eq. 20)."""
        return nominal_plant_parameters(self.plant, self.nominal_mass_factor, self.nominal_inertia_factor)

    @property
    def n_links(self) -> int:
        return self.plant.n_links

    @classmethod
    def from_fmu_parameters(cls, fields: dict, modes) -> "SlowControllerParameters":
        """From `slow_table(modes).fields(values)`."""
        plant, rest = PlantParameters.nested_in(fields, modes)
        return cls(plant=plant, **rest)


# The plant fields the slow controller's nominal model (the rigid M_ss, h_ss) depends on.
RIGID_PLANT_FIELDS = ("l0", "m0", "J0", "lengths", "rho", "hub_mass", "hub_inertia")


def slow_table(modes) -> ParameterTable:
    """The SlowController FMU's parameters: the Table 1 gains, eta2, the fuzzy rules and the
    nominal-model factors (chosen_values), the DSC-wAFA / DSC-woAFA switch, and the rigid
    parameters of the controlled plant (plant/parameters.py names: an SSP or `--set plant.X`
    binds them to the plant and to this controller alike)."""
    d = SlowControllerParameters(plant=PlantParameters.for_structure(modes))
    rows = [FmuParameter("c1", "c1", None, "1/s", "First surface gain c1 (Eq. 25, Table 1)", d.c1),
            FmuParameter("c2", "c2", None, "N.m.s", "Second surface gain c2 (Eq. 34, Table 1; N m per rad/s)", d.c2),
            FmuParameter("eta2", "eta2", None, "s", "Filter time constant eta2 (Eq. 26)", d.eta2),
            FmuParameter("beta1", "beta1", None, "1", "Adaptation gain beta1 = diag(beta1) (Eq. 35, Table 1)", d.beta1),
            FmuParameter("beta2", "beta2", None, "1", "Adaptation gain beta2 = diag(beta2) (Eq. 36, Table 1)",
                         d.beta2[0]),
            FmuParameter("lambda1", "lambda1", None, "1/s", "Leakage of W_hat (Eq. 35, Table 1)", d.lambda1),
            FmuParameter("lambda2", "lambda2", None, "1/s", "Leakage of mu_hat (Eq. 36, Table 1)", d.lambda2),
            FmuParameter("n_rules", "n_rules", None, "1", "Number of fuzzy rules gamma (Table 1)", d.n_rules,
                         kind="integer"),
            FmuParameter("use_approximator", "use_approximator", None, "1",
                         "Adaptive fuzzy approximator on (DSC-wAFA) or off (DSC-woAFA)", True, kind="boolean"),
            FmuParameter("fuzzy_centre_min", "fuzzy_centre_min", None, "1",
                         "Centre of the first fuzzy rule (rules evenly spaced)", d.fuzzy_centre_min),
            FmuParameter("fuzzy_centre_max", "fuzzy_centre_max", None, "1", "Centre of the last fuzzy rule",
                         d.fuzzy_centre_max),
            FmuParameter("fuzzy_width", "fuzzy_widths", None, "1", "Width b of every Gaussian membership (Eq. 31)",
                         d.fuzzy_widths),
            FmuParameter("nominal_mass_factor", "nominal_mass_factor", None, "1",
                         "Nominal/true ratio of m0 and rho in M_ss_hat", d.nominal_mass_factor),
            FmuParameter("nominal_inertia_factor", "nominal_inertia_factor", None, "1",
                         "Nominal/true ratio of J0 in M_ss_hat", d.nominal_inertia_factor),
            FmuParameter("robust_term", "robust_term", None, "1",
                         "NOT IN THE PAPER: robust anti-dead-zone term -robust_gain tanh(sigma_j / robust_width) added to "
                         "tau_c of each joint (off: Eq. 34 exactly)", False, kind="boolean"),
            FmuParameter("robust_gain", "robust_gain", None, "N.m",
                         "Bound k_r of the robust term (above the dead-zone remainder bound m max(b_r, -b_l))",
                         d.robust_gain),
            FmuParameter("robust_width", "robust_width", None, "rad/s",
                         "Boundary-layer width eps of the tanh in the robust term", d.robust_width),
            FmuParameter("robust_rate_weight", "robust_rate_weight", None, "1",
                         "Weight lambda_r of the filtered rate in the surface sigma = c1 s1 - lambda_r dv2d/c1 "
                         "of the robust term (dv2d: the DSC filter rate of Eq. 26)", d.robust_rate_weight)]
    plant_rows = [e for e in plant_table(modes, prefix="plant.", of=" of the controlled plant (nominal model)",
                                         damping=False)
                  if e.field.split(".", 1)[1] in RIGID_PLANT_FIELDS]
    return ParameterTable(rows + plant_rows)


def _int_exp(a: float, b: float, h: float) -> float:
    """int_0^h exp(-a (h - s)) exp(-b s) ds, without cancellation or overflow (a, b >= 0)."""
    d = abs(a - b) * h
    phi1 = 1.0 - 0.5 * d if d < 1e-8 else -math.expm1(-d) / d       # (1 - e^-d)/d
    return math.exp(-min(a, b) * h) * h * phi1


class SlowController:
    """The slow controller with explicit state (see module docstring).

    All methods take the state and the inputs (q, q', q_d, q_d') and are pure (no hidden state
    except caches of constants), so the FMU, the monolithic ODE and the tests share them.
    """

    def __init__(self, params: SlowControllerParameters | None = None, n_links: int | None = None):
        self.params = p = SlowControllerParameters() if params is None else params
        if n_links is not None and n_links != p.n_links:
            raise ParameterError("n_links", n_links, f"the nominal plant has {p.n_links} links")
        n1 = p.n_links + 1
        self.n_q = n1
        self.n_rules = g = p.n_rules
        self.n_state = n1 + g * n1 + n1
        self.rigid = FastRigidModel(p.nominal_plant)
        self.basis = FuzzyBasis(p.fuzzy_centres, p.fuzzy_widths, dim=4 * n1)
        self._beta2 = np.array(p.beta2)
        self._sl_v2d = slice(0, n1)
        self._sl_W = slice(n1, n1 + g * n1)
        self._sl_mu = slice(n1 + g * n1, self.n_state)
        self._A = np.empty(4 * n1)
        self._h_cache = None

    # -------------------------------------------------------------- state access
    def split(self, state):
        """Views (v2d, W (gamma, n+1), mu) into a state vector."""
        return (state[self._sl_v2d], state[self._sl_W].reshape(self.n_rules, self.n_q), state[self._sl_mu])

    def initial_state(self, q, dq, qd, dqd) -> np.ndarray:
        """v2d(0) = v2~(0) (Eq. 26), W(0) = 0, mu(0) = 0."""
        x = np.zeros(self.n_state)
        x[self._sl_v2d] = np.asarray(dqd, float) - self.params.c1 * (np.asarray(q, float) - qd)
        return x

    def fuzzy_input(self, q, dq, qd, dqd) -> np.ndarray:
        """A = [v1; v2; q_d; q_d'] (Eq. 29), in a buffer reused by the next call."""
        n1, A = self.n_q, self._A
        A[:n1], A[n1:2 * n1], A[2 * n1:3 * n1], A[3 * n1:] = q, dq, qd, dqd
        return A

    def _surfaces(self, state, q, dq, qd, dqd):
        p = self.params
        s1 = q - qd                                    # Eq. 24
        v2t = dqd - p.c1 * s1                          # Eq. 25
        v2d = state[self._sl_v2d]
        s2 = dq - v2d                                  # Eq. 27
        return s1, v2t, v2d, s2

    # -------------------------------------------------------------- Eq. 34
    def output(self, state, q, dq, qd, dqd) -> np.ndarray:
        """tau_c of Eq. 34 (before the dead zone), with v2d' = (v2~ - v2d) / eta2 (Eq. 26)."""
        p = self.params
        q = np.asarray(q, float); dq = np.asarray(dq, float)
        qd = np.asarray(qd, float); dqd = np.asarray(dqd, float)
        s1, v2t, v2d, s2 = self._surfaces(state, q, dq, qd, dqd)
        dv2d = (v2t - v2d) / p.eta2
        M, hw = self.rigid.M_and_hw(q, dq, v2d)
        tau = hw + M @ dv2d - p.c2 * s2 - s1
        if p.use_approximator:
            O = self.basis(self.fuzzy_input(q, dq, qd, dqd))
            tau -= O @ state[self._sl_W].reshape(self.n_rules, self.n_q) + state[self._sl_mu]
        if p.robust_term:                              # ours, not the paper's (module docstring)
            sigma = p.c1 * s1[1:] - p.robust_rate_weight * dv2d[1:] / p.c1
            tau[1:] -= p.robust_gain * np.tanh(sigma / p.robust_width)
        return tau

    # -------------------------------------------------------------- Eqs. 26, 35, 36
    def derivatives(self, state, q, dq, qd, dqd) -> np.ndarray:
        """d/dt of [v2d, W, mu]: Eq. 26, Eq. 35, Eq. 36 (W, mu frozen at zero without the
        approximator)."""
        p = self.params
        q = np.asarray(q, float); dq = np.asarray(dq, float)
        s1, v2t, v2d, s2 = self._surfaces(state, q, dq, qd, dqd)
        d = np.zeros(self.n_state)
        d[self._sl_v2d] = (v2t - v2d) / p.eta2
        if p.use_approximator:
            O = self.basis(self.fuzzy_input(q, dq, qd, dqd))
            W = state[self._sl_W].reshape(self.n_rules, self.n_q)
            d[self._sl_W] = (p.beta1 * np.outer(O, s2) - p.lambda1 * W).ravel()
            d[self._sl_mu] = self._beta2 * s2 - p.lambda2 * state[self._sl_mu]
        return d

    def _step_constants(self, h):
        c = self._h_cache
        if c is not None and c[0] == h:
            return c[1]
        p = self.params
        r = 1.0 / p.eta2
        consts = (math.exp(-r * h),
                  math.exp(-p.lambda1 * h), _int_exp(p.lambda1, 0.0, h), _int_exp(p.lambda1, r, h),
                  math.exp(-p.lambda2 * h), _int_exp(p.lambda2, 0.0, h), _int_exp(p.lambda2, r, h))
        self._h_cache = (h, consts)
        return consts

    def update(self, state, q, dq, qd, dqd, h) -> np.ndarray:
        """State at t + h with the inputs held over [t, t + h], in closed form (any h >= 0).

        With the inputs held, v2~ is constant, so Eq. 26 gives
            v2d(s) = v2~ + (v2d(t) - v2~) e^{-s/eta2},  s2(s) = a + b e^{-s/eta2},
            a = q' - v2~, b = v2~ - v2d(t);
        O(A) is constant, and Eqs. 35-36 are linear with that forcing:
            W(t+h) = e^{-lambda1 h} W + beta1 O (a I(lambda1, 0) + b I(lambda1, 1/eta2))^T,
            I(l, r) = int_0^h e^{-l (h - s)} e^{-r s} ds   (same for mu with lambda2, beta2).
        """
        p = self.params
        h = float(h)
        q = np.asarray(q, float); dq = np.asarray(dq, float)
        s1, v2t, v2d, s2 = self._surfaces(state, q, dq, qd, dqd)
        ef, eW, IW0, IWr, em, Im0, Imr = self._step_constants(h)
        new = np.empty(self.n_state)
        new[self._sl_v2d] = v2t + (v2d - v2t) * ef
        if p.use_approximator:
            a = dq - v2t
            b = v2t - v2d
            O = self.basis(self.fuzzy_input(q, dq, qd, dqd))
            new[self._sl_W] = (eW * state[self._sl_W].reshape(self.n_rules, self.n_q)
                               + p.beta1 * np.outer(O, a * IW0 + b * IWr)).ravel()
            new[self._sl_mu] = em * state[self._sl_mu] + self._beta2 * (a * Im0 + b * Imr)
        else:
            new[self._sl_W] = state[self._sl_W]
            new[self._sl_mu] = state[self._sl_mu]
        return new
