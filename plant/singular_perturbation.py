"""Rigid slow subsystem and singular-perturbation blocks (Eqs. 9-18, docs/conventions.md).

Barred quantities are evaluated at the current q with delta = 0, delta' = 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import SpaceRobotModel


@dataclass(frozen=True)
class FastSubsystem:
    """Blocks of Eqs. 10-18 at one configuration q (delta = 0)."""

    N_ss: np.ndarray      # (n+1, n+1)
    N_sf: np.ndarray      # (n+1, nd)
    N_fs: np.ndarray      # (nd, n+1)
    N_ff: np.ndarray      # (nd, nd)
    eps: float            # eps^2 = 1 / min(diag K_delta)
    K_tilde: np.ndarray   # eps^2 K_delta, (nd, nd)
    A: np.ndarray         # Eq. 55: [[0, I], [-N_ff K~, 0]]
    B: np.ndarray         # Eq. 55: [[0], [N_fs]]


class RigidModel:
    """The slow (rigid, delta = 0) subsystem of Eq. 15 and the fast-subsystem blocks.

    Built on a SpaceRobotModel, so a controller's nominal model is simply a RigidModel of a
    plant with nominal parameters.
    """

    def __init__(self, model: SpaceRobotModel):
        self.model = model
        lay = model.layout
        self.n_q = lay.n_q
        self.n_delta = lay.n - lay.n_q
        K_delta = model.K[lay.delta, lay.delta]
        self.eps = 1.0 / np.sqrt(np.min(np.diag(K_delta)))
        self.K_tilde = self.eps**2 * K_delta
        self._x = np.zeros(lay.n)
        self._v = np.zeros(lay.n)

    def _state(self, q, dq=None):
        x = self._x.copy()
        x[: self.n_q] = q
        if dq is None:
            return x
        v = self._v.copy()
        v[: self.n_q] = dq
        return x, v

    def M_ss(self, q) -> np.ndarray:
        """Rigid mass matrix M_ss(q) (Eq. 15)."""
        return self.model.mass_matrix(self._state(q))[: self.n_q, : self.n_q]

    def h_ss(self, q, dq) -> np.ndarray:
        """Rigid Coriolis matrix from Christoffel symbols: M_ss' - 2 h_ss skew (Eq. 15)."""
        x, v = self._state(q, dq)
        return self.model.coriolis_matrix(x, v)[: self.n_q, : self.n_q]

    def M_h(self, q, dq):
        """M_ss(q) and h_ss(q, q') together (one kinematics evaluation each)."""
        x, v = self._state(q, dq)
        M = self.model.mass_matrix(x)[: self.n_q, : self.n_q]
        h = self.model.coriolis_matrix(x, v)[: self.n_q, : self.n_q]
        return M, h

    def N_blocks(self, q):
        """N = M^-1 at (q, delta = 0), partitioned into slow and fast blocks (Eq. 10)."""
        N = np.linalg.inv(self.model.mass_matrix(self._state(q)))
        s = self.n_q
        return N[:s, :s], N[:s, s:], N[s:, :s], N[s:, s:]

    def fast_subsystem(self, q) -> FastSubsystem:
        """A and B of Eq. 55 at q."""
        N_ss, N_sf, N_fs, N_ff = self.N_blocks(q)
        nd = self.n_delta
        A = np.zeros((2 * nd, 2 * nd))
        A[:nd, nd:] = np.eye(nd)
        A[nd:, :nd] = -N_ff @ self.K_tilde
        B = np.zeros((2 * nd, self.n_q))
        B[nd:, :] = N_fs
        return FastSubsystem(N_ss, N_sf, N_fs, N_ff, self.eps, self.K_tilde, A, B)

    def z_bar(self, q, dq, tau_s) -> np.ndarray:
        """Slow manifold of Eq. 14: z_bar = K~^-1 N_ff^-1 [-(N c)_f + N_fs tau_s], with c the
        velocity terms at (q, q', delta = 0, delta' = 0)."""
        x, v = self._state(q, dq)
        M, c = self.model.mass_and_velocity_terms(x, v)
        N = np.linalg.inv(M)
        s = self.n_q
        rhs = -(N @ c)[s:] + N[s:, :s] @ np.asarray(tau_s, dtype=float)
        return np.linalg.solve(self.K_tilde, np.linalg.solve(N[s:, s:], rhs))

    def fast_state(self, z, dz, z_bar) -> np.ndarray:
        """P = [p1; p2], p1 = z - z_bar, p2 = eps z' (Eqs. 16-18)."""
        return np.concatenate((np.asarray(z) - z_bar, self.eps * np.asarray(dz)))

    def fast_state_from_plant(self, x, v, z_bar) -> np.ndarray:
        """P from the plant's delta, delta': z = delta / eps^2, so p2 = delta' / eps."""
        s = self.n_q
        return np.concatenate((np.asarray(x[s:]) / self.eps**2 - z_bar, np.asarray(v[s:]) / self.eps))
