"""Linear quadratic regulator of the fast subsystem (Eqs. 14, 16-18, 55-58).

Time scales. Eq. 55, dP/dvarpi = A P + B tau_f, is written in the FAST time varpi = t / eps
(Eqs. 17-18), so in real time dP/dt = (A P + B tau_f) / eps, and a closed-loop eigenvalue
lambda of A - B K is lambda / eps rad/s in real time (eps = 0.0447 s^(1/2)... dimensionally
eps^2 = 1 / min k; numerically 1/eps = 22.4 in the paper's units).

- `continuous_lqr(A, B, Q, R)`: the paper's design (Eqs. 56-58) on (A, B) as given. Because the
  real-time system (A/eps, B/eps) with the real-time cost int (P'QP + u'Ru) dvarpi =
  int (P'(Q/eps)P + u'(R/eps)u) dt has the Riccati equation of Eq. 58 divided by eps, the gain
  K = R^-1 B^T Xi and Xi are the same in both time scales: a continuous gain needs no rescaling.
- `discrete_lqr(A, B, Q, R, Ts, eps)`: for a controller sampled every Ts seconds of REAL time
  with a zero-order hold on tau_f: the real-time plant (A/eps, B/eps) is discretized exactly
  (ZOH), and the continuous real-time cost (Q/eps, R/eps) is integrated exactly over each
  sample period (Van Loan), giving Q_d, R_d and the cross term N_d. With that scaling the
  discrete Riccati solution tends to the continuous Xi as Ts -> 0, and K_d -> K.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
from scipy.linalg import expm, lapack, solve_continuous_are, solve_discrete_are

from plant import table1
from plant.model import SpaceRobotModel
from plant.fmu_parameters import FmuParameter, ParameterError, ParameterTable
from plant.parameters import PlantParameters, plant_table
from plant.singular_perturbation import RigidModel

from . import chosen_values as cv
from .rigid import SlowManifoldModel

DESIGNS = ("continuous", "discrete")


def continuous_lqr(A, B, Q, R):
    """K, Xi with Xi A + A^T Xi - Xi B R^-1 B^T Xi + Q = 0 (Eq. 58), K = R^-1 B^T Xi (Eq. 57).
    The gain is valid in the time scale of (A, B) and, by the argument of the module
    docstring, also for the same system written in real time."""
    A, B, Q, R = (np.atleast_2d(np.asarray(m, float)) for m in (A, B, Q, R))
    Xi = solve_continuous_are(A, B, Q, R)
    Xi = 0.5 * (Xi + Xi.T)
    K = np.linalg.solve(R, B.T @ Xi)
    return K, Xi


def zoh_cost(Ac, Bc, Qc, Rc, Ts):
    """Exact ZOH discretization of x' = Ac x + Bc u and of the cost int (x'Qc x + u'Rc u) dt
    over one period (Van Loan): returns Ad, Bd, Qd, Rd, Nd (cost x'Qd x + 2 x'Nd u + u'Rd u)."""
    nx, nu = Bc.shape
    n = nx + nu
    F = np.zeros((n, n))
    F[:nx, :nx] = Ac
    F[:nx, nx:] = Bc
    W = np.zeros((n, n))
    W[:nx, :nx] = Qc
    W[nx:, nx:] = Rc
    G = np.zeros((2 * n, 2 * n))
    G[:n, :n] = -F.T
    G[:n, n:] = W
    G[n:, n:] = F
    E = expm(G * Ts)
    Phi = E[n:, n:]
    Wd = Phi.T @ E[:n, n:]
    Wd = 0.5 * (Wd + Wd.T)
    return Phi[:nx, :nx], Phi[:nx, nx:], Wd[:nx, :nx], Wd[nx:, nx:], Wd[:nx, nx:]


def discrete_lqr(A, B, Q, R, Ts, eps: float = 1.0):
    """Sampled-data LQR for a controller holding tau_f over Ts seconds of real time.

    (A, B) are in the fast time varpi = t/eps of Eq. 55 (give eps = 1 for a system already in
    real time). Returns K_d (u_k = -K_d P_k) and the discrete Riccati solution Xi_d, which tends
    to the continuous Xi of Eq. 58 as Ts -> 0 (cost scaling in the module docstring)."""
    A, B, Q, R = (np.atleast_2d(np.asarray(m, float)) for m in (A, B, Q, R))
    Ad, Bd, Qd, Rd, Nd = zoh_cost(A / eps, B / eps, Q / eps, R / eps, Ts)
    Xi = solve_discrete_are(Ad, Bd, Qd, Rd, s=Nd)
    Xi = 0.5 * (Xi + Xi.T)
    K = np.linalg.solve(Rd + Bd.T @ Xi @ Bd, Bd.T @ Xi @ Ad + Nd.T)
    return K, Xi


def _weight(name, value, size, definite):
    M = np.asarray(value, dtype=float)
    if M.ndim == 0:
        M = float(M) * np.eye(size)
    elif M.ndim == 1:
        M = np.diag(M)
    if M.shape != (size, size):
        raise ParameterError(name, reason=f"shape {M.shape}, expected ({size}, {size})")
    if not np.all(np.isfinite(M)):
        raise ParameterError(name, value, "must be finite")
    if not np.allclose(M, M.T, rtol=1e-12, atol=1e-14 * max(1.0, np.abs(M).max())):
        raise ParameterError(name, reason="must be symmetric")
    ev = np.linalg.eigvalsh(M)
    tol = 1e-12 * max(1.0, np.abs(ev).max())
    if definite and ev.min() <= tol:
        raise ParameterError(name, reason=f"must be positive definite (min eigenvalue {ev.min():.3g})")
    if not definite and ev.min() < -tol:
        raise ParameterError(name, reason=f"must be positive semi-definite (min eigenvalue {ev.min():.3g})")
    return M


@dataclass(frozen=True)
class FastControllerParameters:
    """LQR weights (Table 1: Q = I, R = I), the design and its sample period, gain scheduling,
    the design configuration, and the plant the gain is computed from.

    plant defaults to Table 1's: the vibration controller is designed from the flexible model
    of the plant it controls (stiffnesses, mode shapes, N blocks, eps), which the paper treats
    as known; the paper's robustness claim concerns the slow controller's inertia parameters.
    reschedule_interval: 0 = gain fixed at q_design, > 0 = recomputed at the current q every
    reschedule_interval seconds (gain scheduling).
    """

    Q: object = table1.LQR_Q
    R: object = table1.LQR_R
    design: str = "continuous"
    sample_period: float = cv.FAST_SAMPLE_PERIOD
    reschedule_interval: float = 0.0
    q_design: Tuple[float, ...] = table1.Q_DESIRED
    plant: Optional[PlantParameters] = None

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)
        nom = PlantParameters() if self.plant is None else self.plant
        if not isinstance(nom, PlantParameters):
            raise ParameterError("plant", nom, "must be a PlantParameters")
        set_("plant", nom)
        if self.design not in DESIGNS:
            raise ParameterError("design", self.design, f"must be one of {DESIGNS}")
        qd = tuple(float(v) for v in self.q_design)
        if len(qd) != nom.n_links + 1:
            raise ParameterError("q_design", qd, f"expected {nom.n_links + 1} values")
        for i, v in enumerate(qd):
            if not math.isfinite(v):
                raise ParameterError("q_design", v, "must be finite", index=i)
        set_("q_design", qd)
        nd = sum(nom.modes) + 1
        n1 = nom.n_links + 1
        Qm = _weight("Q", self.Q, 2 * nd, definite=False)
        Rm = _weight("R", self.R, n1, definite=True)
        set_("Q", Qm if np.ndim(self.Q) else float(self.Q))
        set_("R", Rm if np.ndim(self.R) else float(self.R))
        set_("_Qm", Qm)
        set_("_Rm", Rm)
        for name in ("sample_period", "reschedule_interval"):
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError) as exc:
                raise ParameterError(name, v, "expected a number") from exc
            if not math.isfinite(v) or v < 0 or (name == "sample_period" and v == 0):
                raise ParameterError(name, v, f"must be finite and {'> 0' if name == 'sample_period' else '>= 0'}")
            set_(name, v)

    @classmethod
    def from_fmu_parameters(cls, fields: dict, modes) -> "FastControllerParameters":
        """From `fast_table(modes).fields(values)`."""
        plant, rest = PlantParameters.nested_in(fields, modes)
        return cls(plant=plant, **rest)


def fast_table(modes) -> ParameterTable:
    """The FastController FMU's parameters: the LQR weights (Table 1), the design (an integer
    code) and its sample period, gain scheduling, the design configuration (Table 1 q_d), and
    the physical parameters of the controlled plant the gain is designed on (plant/parameters.py
    names: an SSP or `--set plant.X` binds them to the plant and to this controller alike)."""
    d = FastControllerParameters(plant=PlantParameters.for_structure(modes))
    rows = [FmuParameter("Q", "Q", None, "1", "State weight: Q = diag(Q) (Eq. 56, Table 1)", d.Q),
            FmuParameter("R", "R", None, "1", "Control weight: R = diag(R) (Eq. 56, Table 1)", d.R),
            FmuParameter("design", "design", None, "1",
                         "LQR design: 0 continuous (the paper's), 1 discrete for sample_period (ZOH)", d.design,
                         kind="integer", choices=DESIGNS),
            FmuParameter("sample_period", "sample_period", None, "s",
                         "Sample period of the discrete design (use the communication step)", d.sample_period),
            FmuParameter("reschedule_interval", "reschedule_interval", None, "s",
                         "Gain recomputed every this many seconds (0: fixed)", d.reschedule_interval)]
    rows += [FmuParameter(f"q_design{i}", "q_design", i, "rad", f"q{i} of the design configuration (Table 1 q_d)",
                          d.q_design[i]) for i in range(len(d.q_design))]
    plant_rows = list(plant_table(modes, prefix="plant.", of=" of the controlled plant (LQR design model)",
                                  damping=False))
    return ParameterTable(rows + plant_rows)


class FastController:
    """tau_f = -K P (Eq. 57), P = [z - z_bar; eps z'] from the plant's delta, delta'
    (Eqs. 14, 16), z = delta / eps^2, with z_bar of Eq. 14 using the slow command tau_c in
    place of tau_s (docs/conventions.md: the dead zone is unknown to the controllers)."""

    def __init__(self, params: FastControllerParameters | None = None, q_design=None):
        self.params = p = FastControllerParameters() if params is None else params
        self.model = SpaceRobotModel(p.plant)
        self.rigid = RigidModel(self.model)
        lay = self.model.layout
        self.n_q = lay.n_q
        self.n_delta = lay.n - lay.n_q
        self.eps = self.rigid.eps
        self._inv_eps = 1.0 / self.eps
        self._inv_eps2 = 1.0 / self.eps**2
        Kt = self.rigid.K_tilde
        if not np.allclose(Kt, np.diag(np.diag(Kt))):
            raise ValueError("K_tilde is expected diagonal (modal stiffness)")
        self._inv_Ktilde = 1.0 / np.diag(Kt)
        self.manifold = SlowManifoldModel(self.model)
        q_design = np.asarray(p.q_design if q_design is None else q_design, float)
        self.q_design = q_design
        self._next_reschedule = p.reschedule_interval if p.reschedule_interval > 0 else math.inf
        self.n_reschedules = 0
        self.design_at(q_design)

    def gain_at(self, q):
        """(K, Xi, FastSubsystem) of the chosen design at configuration q."""
        p = self.params
        fs = self.rigid.fast_subsystem(np.asarray(q, float))
        if p.design == "continuous":
            K, Xi = continuous_lqr(fs.A, fs.B, p._Qm, p._Rm)
        else:
            K, Xi = discrete_lqr(fs.A, fs.B, p._Qm, p._Rm, p.sample_period, self.eps)
        return K, Xi, fs

    def design_at(self, q):
        self.K, self.Xi, self.fast_subsystem = self.gain_at(q)
        self._K = np.ascontiguousarray(self.K)

    def hold_spectral_radius(self, h: float) -> float:
        """Spectral radius of the fast subsystem (Eq. 55, in real time: A/eps, B/eps) under this
        gain held over h seconds (zero-order hold, tau_f = -K P sampled at the start of each
        hold): below 1, the sampled fast loop is stable."""
        fs, eps = self.fast_subsystem, self.eps
        n, m = fs.B.shape
        F = np.zeros((n + m, n + m))
        F[:n, :n] = fs.A / eps
        F[:n, n:] = fs.B / eps
        E = expm(F * h)
        return float(np.max(np.abs(np.linalg.eigvals(E[:n, :n] - E[:n, n:] @ self.K))))

    def largest_stable_step(self, h_min: float = 1e-7, h_max: float = 1.0, rtol: float = 1e-3) -> float:
        """The largest hold h for which `hold_spectral_radius(h)` < 1 (log-grid scan, 10 points
        per decade, from h_min up to the first unstable h, then bisection to rtol); h_max if the
        whole range is stable, 0 if h_min is not. What the FMU warns against: a communication
        step beyond this makes the fast subsystem diverge or chatter on its own, whatever the
        rest of the loop does (the whole loop's limit, orchestrator/stability.py, can be lower)."""
        grid = np.geomspace(h_min, h_max, int(10 * np.log10(h_max / h_min)) + 1)
        lo = None
        for h in grid:
            if self.hold_spectral_radius(h) < 1.0:
                lo = h
                continue
            if lo is None:
                return 0.0
            hi = h
            while hi / lo > 1 + rtol:
                mid = np.sqrt(lo * hi)
                if self.hold_spectral_radius(mid) < 1.0:
                    lo = mid
                else:
                    hi = mid
            return float(lo)
        return float(h_max)

    def maybe_reschedule(self, t, q) -> bool:
        """Recompute the gain at q if t has reached the next multiple of reschedule_interval."""
        if t + 1e-12 < self._next_reschedule:
            return False
        T = self.params.reschedule_interval
        self.design_at(q)
        self.n_reschedules += 1
        self._next_reschedule = (math.floor(t / T + 1e-9) + 1) * T
        return True

    def gain_state(self):
        """The scheduling state (K, next reschedule time, count), for FMU get/set state."""
        return (self.K.copy(), self._next_reschedule, self.n_reschedules)

    def restore_gain_state(self, state) -> None:
        """Restore what `gain_state` returned (the gain active then and the schedule)."""
        K, nxt, count = state
        self.K = np.array(K, dtype=float)
        self._K = np.ascontiguousarray(self.K)
        self._next_reschedule = float(nxt)
        self.n_reschedules = int(count)

    def z_bar(self, q, dq, tau_c) -> np.ndarray:
        """Eq. 14 in the equivalent Schur form z_bar = K~^-1 [M_fs M_ss^-1 (c_s - tau) - c_f]
        (since N_ff^-1 N_fs = -M_fs M_ss^-1 and N_ff^-1 (N c)_f = c_f - M_fs M_ss^-1 c_s), with
        M and c at (q, q', delta = 0, delta' = 0), from the exact trigonometric form of
        SlowManifoldModel (tested against plant.singular_perturbation.RigidModel.z_bar)."""
        n1 = self.n_q
        Ms, c = self.manifold.evaluate(np.asarray(q, float), np.asarray(dq, float))
        # M_ss is SPD: Cholesky solve through LAPACK (numpy's solve costs ~5 us more)
        _, y, info = lapack.dposv(Ms[:n1], c[:n1] - tau_c)
        if info != 0:
            raise np.linalg.LinAlgError(f"M_ss not positive definite at q={q!r}")
        return (Ms[n1:] @ y - c[n1:]) * self._inv_Ktilde

    def fast_state(self, q, dq, delta, ddelta, tau_c) -> np.ndarray:
        """P = [delta/eps^2 - z_bar; delta'/eps] (Eq. 16)."""
        zb = self.z_bar(q, dq, tau_c)
        return np.concatenate((np.asarray(delta, float) * self._inv_eps2 - zb,
                               np.asarray(ddelta, float) * self._inv_eps))

    def output(self, q, dq, delta, ddelta, tau_c) -> np.ndarray:
        """tau_f = -K P (Eq. 57)."""
        return -(self._K @ self.fast_state(q, dq, delta, ddelta, np.asarray(tau_c, float)))