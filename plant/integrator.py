"""Fixed-step integration of the plant over one communication step (inputs held).

Classical RK4 on y = [x; x'] with a substep derived from the highest natural frequency of the
model linearized at the configuration where the integrator is set up:

    h_sub <= SUBSTEP_FRACTION / omega_max,   n_sub = ceil(h / h_sub).

Why RK4 and this fraction: the stiff part of the plant is its top vibration mode (504 rad/s in
the paper configuration, carried mostly by the nearly massless cantilever joint). RK4's phase
error per unit time for an oscillator is about omega (omega h)^4 / 120, and the global error
scales as h^4. Measured against solve_ivp (rtol 1e-11) over 2 s of the paper configuration with
a smooth torque sampled at 1 ms (max over all states), and the work-energy balance over 20 s
(|E(20) - E(0) - W| / |W|, W the work of the held torques):

    fraction   substeps per 1 ms   position error   velocity error   energy balance, 20 s
    0.05       13                  2.2e-10          1.2e-7           5.5e-7     <- default
    0.07        9                                                    8.1e-7
    0.10        7                  2.7e-9           1.4e-6           1.3e-5
    0.20        4                  2.5e-8           1.3e-5
    0.30        3                  8.0e-8           4.1e-5

The energy balance is the binding requirement (1e-6): 0.05 meets it with a factor 2 and keeps
the states 800 (velocities) and 4500 (positions) times below their 1e-4 / 1e-6 bounds, for any
communication step (tested from 20 us to 10 ms).
"""
from __future__ import annotations

import math

import numpy as np

from .model import SpaceRobotModel

SUBSTEP_FRACTION = 0.05
# The top frequency moves with the relative joint angles (paper configuration: 502 rad/s at
# q(0), 538 rad/s with the arm straight); the margin keeps omega h <= SUBSTEP_FRACTION over that range.
FREQUENCY_MARGIN = 1.25


class PlantIntegrator:
    """Advances y = [x; x'] over [t, t + h] with torques held constant."""

    def __init__(self, model: SpaceRobotModel, x_ref=None, substep_fraction: float = SUBSTEP_FRACTION):
        self.model = model
        self.N = model.layout.n
        omega_max = float(np.max(model.natural_frequencies(x_ref)))
        # Rigid-only models (no modes, infinite stiffness) still need a finite substep.
        self.omega_max = FREQUENCY_MARGIN * max(omega_max, 1.0)
        self.h_max = substep_fraction / self.omega_max
        self._tau = np.zeros(model.layout.n_q)

    def substeps(self, h: float) -> int:
        return max(1, math.ceil(h / self.h_max - 1e-9))

    def _f(self, y, tau):
        N = self.N
        a = self.model.accelerations(y[:N], y[N:], tau)
        return np.concatenate((y[N:], a))

    def step(self, y, tau, h: float) -> np.ndarray:
        """y(t + h) from y(t) by n_sub RK4 substeps; returns a new array."""
        n_sub = self.substeps(h)
        dt = h / n_sub
        f = self._f
        y = np.array(y, dtype=float)
        for _ in range(n_sub):
            k1 = f(y, tau)
            k2 = f(y + 0.5 * dt * k1, tau)
            k3 = f(y + 0.5 * dt * k2, tau)
            k4 = f(y + dt * k3, tau)
            y = y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return y
