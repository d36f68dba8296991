"""Assumed modes (Eq. 1) and the shape integrals computed once per parameter set.

Mode shapes follow docs/conventions.md, un-normalized so that xi is in metres:
- links 1..n-1, simply supported: phi_j(X) = sin(j pi X / l);
- link n, cantilever clamped at O_n:
  phi_j(X) = cosh(b_j X) - cos(b_j X) - C_j (sinh(b_j X) - sin(b_j X)).

The point velocity field of link i is linear in the basis f(X) = [1, X, phi_1 .. phi_k]
(see `model.py`), so all that the kinetic energy needs from X is the Gram matrix
S_i = int rho f f^T dX and the first moments m_i = int rho f dX; the strain energy needs
K_i = EI int phi'' phi''^T dX. These are the "shape integrals" of flexible multibody dynamics;
the hot path never integrates over X again.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import brentq


def cantilever_roots(k: int) -> np.ndarray:
    """The first k positive roots s_j = b_j l of 1 + cos(s) cosh(s) = 0."""
    # 1 + cos s cosh s = 0  <=>  cos s + 1/cosh s = 0 (better conditioned for large s).
    f = lambda s: np.cos(s) + 1.0 / np.cosh(s)
    roots = []
    for j in range(1, k + 1):
        guess = (2 * j - 1) * np.pi / 2
        roots.append(brentq(f, guess - 0.5, guess + 0.5, xtol=1e-15, rtol=1e-15, maxiter=200))
    return np.array(roots)


def _cantilever(X: np.ndarray, length: float, k: int, derivative: int) -> np.ndarray:
    """phi_j(X) (derivative 0) or phi_j''(X) (derivative 2), shape (k, len(X)).

    Evaluated in a cancellation-free form: cosh y - C sinh y = ((1-C) e^y + (1+C) e^-y) / 2,
    with 1 - C computed without subtracting nearly equal numbers, so higher modes stay accurate.
    """
    s = cantilever_roots(k)[:, None]
    b = s / length
    y = b * np.asarray(X)[None, :]
    denom = np.sinh(s) + np.sin(s)
    C = (np.cosh(s) + np.cos(s)) / denom
    one_minus_C = (-np.exp(-s) + np.sin(s) - np.cos(s)) / denom
    one_plus_C = 1.0 + C
    # exp(y) * (1 - C) stays bounded because 1 - C ~ 2 exp(-s).
    hyp_minus = 0.5 * (one_minus_C * np.exp(y) + one_plus_C * np.exp(-y))   # cosh y - C sinh y
    if derivative == 0:
        return hyp_minus - np.cos(y) + C * np.sin(y)
    if derivative == 2:
        return b**2 * (hyp_minus + np.cos(y) - C * np.sin(y))
    raise ValueError(f"derivative={derivative}: only 0 and 2 are implemented")


def _simply_supported(X: np.ndarray, length: float, k: int, derivative: int) -> np.ndarray:
    j = np.arange(1, k + 1)[:, None]
    w = j * np.pi / length
    if derivative == 0:
        return np.sin(w * np.asarray(X)[None, :])
    if derivative == 2:
        return -(w**2) * np.sin(w * np.asarray(X)[None, :])
    raise ValueError(f"derivative={derivative}: only 0 and 2 are implemented")


def mode_shapes(X, length: float, k: int, cantilever: bool, derivative: int = 0) -> np.ndarray:
    """Mode shapes phi_1..phi_k (or their second derivatives) at abscissae X, shape (k, len(X))."""
    X = np.atleast_1d(np.asarray(X, dtype=float))
    if k == 0:
        return np.zeros((0, X.size))
    fn = _cantilever if cantilever else _simply_supported
    return fn(X, length, k, derivative)


def _gauss(length: float, k: int):
    order = max(64, 12 * k + 16)  # exact enough for products of two modes up to mode k
    x, w = np.polynomial.legendre.leggauss(order)
    return 0.5 * length * (x + 1.0), 0.5 * length * w


class LinkShapes:
    """Shape integrals of one link: basis f = [1, X, phi_1..phi_k].

    gram:      S = int rho f f^T dX  (+ hub mass at X = 0, where f = [1, 0, 0..])
    moment:    m = int rho f dX      (+ hub mass)
    stiffness: K = EI int phi'' phi''^T dX (diagonal for these modes)
    """

    def __init__(self, length: float, rho: float, EI: float, k: int, cantilever: bool,
                 hub_mass: float = 0.0):
        self.length, self.rho, self.EI, self.k, self.cantilever = length, rho, EI, k, cantilever
        X, w = _gauss(length, k)
        f = np.vstack([np.ones_like(X), X, mode_shapes(X, length, k, cantilever)])
        self.gram = rho * (f * w) @ f.T
        self.moment = rho * f @ w
        self.gram[0, 0] += hub_mass
        self.moment[0] += hub_mass
        d2 = mode_shapes(X, length, k, cantilever, derivative=2)
        self.stiffness = EI * (d2 * w) @ d2.T
        # Orthogonality of the modes makes K diagonal; remove quadrature round-off.
        self.stiffness = np.diag(np.diag(self.stiffness))

    def shapes_at(self, X) -> np.ndarray:
        return mode_shapes(X, self.length, self.k, self.cantilever)
