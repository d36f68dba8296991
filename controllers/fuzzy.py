"""Fuzzy basis functions of the approximator (Eqs. 29-31).

O_k(A) = prod_j mu_jk(A_j) / sum_l prod_j mu_jl(A_j),  mu_jk(A_j) = exp(-(A_j - a_jk)^2 / (2 b_jk^2))
(Eqs. 30-31), over the input A = [v1; v2; q_d; q_d'] of dimension 4(n+1).
"""
from __future__ import annotations

import numpy as np

from plant.parameters import ParameterError


class FuzzyBasis:
    """gamma Gaussian rules over a dim-dimensional input.

    centres, widths: shape (gamma, dim), or shape (gamma,) (one scalar per rule, broadcast over
    all inputs; then `dim` must be given), or a scalar for widths.
    The normalization is done in the log domain (log-sum-exp), so inputs far from every centre
    give the normalized weights of the nearest rules instead of 0/0.
    """

    def __init__(self, centres, widths, dim: int | None = None):
        c = np.asarray(centres, dtype=float)
        if c.ndim == 0:
            c = c.reshape(1)
        if c.ndim == 1:
            if dim is None:
                raise ParameterError("fuzzy centres given per rule: dim must be given")
            c = np.repeat(c[:, None], dim, axis=1)
        if c.ndim != 2 or c.shape[0] < 1:
            raise ParameterError(f"fuzzy_centres shape {c.shape}: expected (gamma, dim) with gamma >= 1")
        gamma, d = c.shape
        w = np.asarray(widths, dtype=float)
        if w.ndim == 1 and w.shape[0] == gamma:
            w = w[:, None]
        w = np.broadcast_to(w, (gamma, d)).copy() if w.size else w
        if w.shape != (gamma, d):
            raise ParameterError(f"fuzzy_widths shape {w.shape}: expected broadcastable to {(gamma, d)}")
        if not np.all(np.isfinite(c)):
            raise ParameterError(f"fuzzy_centres={centres!r}: must be finite")
        if not (np.all(np.isfinite(w)) and np.all(w > 0)):
            raise ParameterError(f"fuzzy_widths={widths!r}: must be finite and > 0")
        self.centres = c
        self.widths = w
        self.gamma, self.dim = gamma, d
        self._inv2w2 = 0.5 / w**2
        # -(A - c)^2 / (2 w^2) summed over j = -(iw @ A^2) + 2 (c iw) @ A - sum(c^2 iw): two
        # small products instead of a (gamma, dim) temporary; the constant is subtracted before
        # the exponential together with the maximum, so the expansion costs no accuracy that
        # matters (rounding relative to |A|^2 / w^2).
        self._ciw2 = 2.0 * c * self._inv2w2
        self._const = np.sum(c * c * self._inv2w2, axis=1)

    def log_weights(self, A) -> np.ndarray:
        """log prod_j mu_jk(A_j) for each rule k (Eq. 31 in the log domain)."""
        diff = np.asarray(A, dtype=float)[None, :] - self.centres
        return -np.einsum("kj,kj->k", diff * diff, self._inv2w2)

    def __call__(self, A) -> np.ndarray:
        """O(A), shape (gamma,): positive, sums to one (Eq. 30)."""
        A = np.asarray(A, dtype=float)
        if np.abs(A).max() < 1e4:        # log-weight rounding <= ~1e-8
            g = self._ciw2 @ A - self._inv2w2 @ (A * A) - self._const
        else:                      # far away: the direct form avoids cancellation
            g = self.log_weights(A)
        g -= g.max()
        e = np.exp(g)
        return e / e.sum()
