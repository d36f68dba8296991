"""A fast evaluator of the rigid slow model M_ss(q), h_ss(q, q') (Eq. 15) for the controllers.

For a planar chain with delta = 0, M_ss(q) depends on q only through the cosines and sines of
the differences of absolute angles theta_b - theta_a (0 <= a < b <= n):

    M_ss(q) = K0 + sum_p [Kc_p cos(phi_p) + Ks_p sin(phi_p)],   phi_p = theta_b - theta_a,

(the plant's mass matrix is Re(sum conj(E_f) E_g T_fg), E = exp(i theta)). The constant
matrices are identified once by least squares from `plant.singular_perturbation.RigidModel`
evaluations (the fit is exact; the residual is checked), so no number is copied and the model
stays the plant's own. Derivatives are then analytic and h_ss follows from the Christoffel
symbols exactly as in the plant (M_ss' - 2 h_ss skew-symmetric).
"""
from __future__ import annotations

import numpy as np

from plant.model import SpaceRobotModel
from plant.parameters import PlantParameters
from plant.singular_perturbation import RigidModel


def relative_angle_design(n1: int, seed: int):
    """The trigonometric basis of the fits: the pair matrix S (phi = S q, the absolute-angle
    differences theta_b - theta_a, 0 <= a < b <= n), random sample configurations Q and the
    design matrix X = [1, cos(phi), sin(phi)] at them (4 samples per unknown and 4 more)."""
    pairs = [(a, b) for a in range(n1) for b in range(a + 1, n1)]
    S = np.zeros((len(pairs), n1))          # phi_p = S_p . q
    for p, (a, b) in enumerate(pairs):
        S[p, a + 1:b + 1] = 1.0
    n_samples = 4 * (2 * len(pairs) + 1) + 4
    Q = np.random.default_rng(seed).uniform(-np.pi, np.pi, size=(n_samples, n1))
    phi = Q @ S.T
    X = np.hstack([np.ones((n_samples, 1)), np.cos(phi), np.sin(phi)])
    return S, Q, X


class FastRigidModel:
    """M_ss(q) and h_ss(q, q') of the rigid model of `params` (Eq. 15), cheap to evaluate."""

    def __init__(self, params: PlantParameters, seed: int = 12345):
        self.params = params
        rigid = RigidModel(SpaceRobotModel(params))
        n1 = params.n_links + 1
        self.n_q = n1
        S, Q, X = relative_angle_design(n1, seed)
        self._S = S
        self._ST = np.ascontiguousarray(S.T)
        P = S.shape[0]
        Y = np.array([rigid.M_ss(q).ravel() for q in Q])
        coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
        resid = np.max(np.abs(X @ coef - Y)) / np.max(np.abs(Y))
        if resid > 1e-10:
            raise RuntimeError(f"rigid model fit residual {resid:.2e}: the trigonometric basis does not fit")
        self.fit_residual = resid
        self._K0 = coef[0].reshape(n1, n1)
        self._Kc = coef[1:1 + P]                 # (P, n1*n1)
        self._Ks = coef[1 + P:]
        self._KcKs = np.vstack([self._Kc, self._Ks])
        self._n1 = n1

    def M_ss(self, q) -> np.ndarray:
        phi = self._S @ q
        return self._K0 + (np.concatenate((np.cos(phi), np.sin(phi))) @ self._KcKs).reshape(self._n1, self._n1)

    def _M_G(self, q):
        phi = self._S @ q
        c, s = np.cos(phi), np.sin(phi)
        n1 = self._n1
        M = self._K0 + (np.concatenate((c, s)) @ self._KcKs).reshape(n1, n1)
        g = c[:, None] * self._Ks - s[:, None] * self._Kc     # d/dphi_p of the p-th term
        G = self._ST @ g                                      # (n1, n1*n1): G_k = dM/dq_k
        return M, G

    def M_h(self, q, dq):
        """M_ss(q) and the Christoffel Coriolis matrix h_ss(q, q')."""
        M, G = self._M_G(np.asarray(q, float))
        n1 = self._n1
        v = np.asarray(dq, float)
        Mdot = (v @ G).reshape(n1, n1)
        X = (G.reshape(n1, n1, n1) @ v).T                    # X_ij = (dM/dq_j v)_i
        return M, 0.5 * (Mdot + X - X.T)

    def M_and_hw(self, q, dq, w):
        """M_ss(q) and h_ss(q, q') w without forming h (the controller's hot path)."""
        M, G = self._M_G(q)
        n1 = self._n1
        G3 = G.reshape(n1, n1, n1)
        t1 = (dq @ G).reshape(n1, n1) @ w
        t2 = (w @ G).reshape(n1, n1) @ dq
        t3 = (G3 @ w) @ dq
        return M, 0.5 * (t1 + t2 - t3)


class SlowManifoldModel:
    """The quantities of Eq. 14 at delta = 0, delta' = 0, cheap to evaluate.

    At delta = 0 the mass matrix blocks M_ss(q), M_fs(q) and the velocity-product coefficients
    C(q) of c(q, q', 0, 0) = [q'^T C_i(q) q']_i (all N rows: slow and fast) depend on q only
    through cos/sin of the absolute-angle differences (the same basis as FastRigidModel: the
    terms linear in delta that d/d delta brings in also carry such factors). They are identified
    once from the plant model (c is quadratic in q', so unit vectors and their pairwise sums
    give C exactly); the fit residual is checked.
    """

    def __init__(self, model: SpaceRobotModel, seed: int = 54321):
        lay = model.layout
        n1, N = lay.n_q, lay.n
        self.n_q, self.N = n1, N
        S, Qs, X = relative_angle_design(n1, seed)
        self._S = S
        P = S.shape[0]
        eye = np.eye(n1)
        rows = []
        for q in Qs:
            x = np.zeros(N); x[:n1] = q
            M = model.mass_matrix(x)
            cq = np.zeros((N, n1, n1))
            single = []
            for j in range(n1):
                v = np.zeros(N); v[:n1] = eye[j]
                single.append(model.velocity_terms(x, v))
                cq[:, j, j] = single[j]
            for j in range(n1):
                for k in range(j + 1, n1):
                    v = np.zeros(N); v[:n1] = eye[j] + eye[k]
                    cjk = 0.5 * (model.velocity_terms(x, v) - single[j] - single[k])
                    cq[:, j, k] = cq[:, k, j] = cjk
            rows.append(np.concatenate([M[:, :n1].ravel(), cq.ravel()]))
        Y = np.array(rows)
        coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
        resid = np.max(np.abs(X @ coef - Y), axis=0)
        scale_M = np.max(np.abs(Y[:, :N * n1]))
        scale_c = max(np.max(np.abs(Y[:, N * n1:])), 1e-300)
        r = max(resid[:N * n1].max() / scale_M, resid[N * n1:].max() / scale_c)
        if r > 1e-9:
            raise RuntimeError(f"slow-manifold fit residual {r:.2e}: the trigonometric basis does not fit")
        self.fit_residual = r
        self._coef = np.ascontiguousarray(coef)
        self._nM = N * n1
        self._basis = np.empty(1 + 2 * P)
        self._basis[0] = 1.0
        self._P = P

    def evaluate(self, q, dq):
        """M[:, :n+1] (N x (n+1): rows [M_ss; M_fs]) and c(q, q', 0, 0) (N,)."""
        phi = self._S @ q
        b = self._basis
        P = self._P
        b[1:1 + P] = np.cos(phi)
        b[1 + P:] = np.sin(phi)
        y = b @ self._coef
        n1, N = self.n_q, self.N
        Ms = y[:self._nM].reshape(N, n1)
        c = (y[self._nM:].reshape(N * n1, n1) @ dq).reshape(N, n1) @ dq
        return Ms, c
