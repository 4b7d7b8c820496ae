"""Plant simulator core: eq. 3 with disturbance, integrated by RK4 sub-steps.

The plant holds the commanded thrust constant over one control period (zero-order
hold) and integrates the continuous dynamics with ``substeps`` classical RK4 steps;
a single 0.2 s RK4 step is not accurate at high yaw rates (notes, pitfalls). The
disturbance is evaluated at the RK4 stage times, so the plant sees w(t), not a
sampled copy. Thrust outside its limits is clamped (the controller must not rely
on it, but a plant never applies an impossible force).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .disturbance import Disturbance, SinusoidalDisturbance
from .vessel_model import NX, VesselParams, dynamics


@dataclass(frozen=True)
class ThrustLimits:
    """Bounds on the applied input (section 5.1): tau_u in [N], tau_r in [N m]."""

    tau_u_min: float = 0.0
    tau_u_max: float = 80.0
    tau_r_min: float = -40.0
    tau_r_max: float = 40.0

    def __post_init__(self) -> None:
        if not (self.tau_u_min < self.tau_u_max and self.tau_r_min < self.tau_r_max):
            raise ValueError(f"thrust limits must satisfy min < max, got {self}")

    @property
    def lower(self) -> np.ndarray:
        return np.array([self.tau_u_min, self.tau_r_min])

    @property
    def upper(self) -> np.ndarray:
        return np.array([self.tau_u_max, self.tau_r_max])

    def clamp(self, tau: np.ndarray) -> np.ndarray:
        """Clamp [tau_u, tau_r] into the limits; a non-finite entry becomes 0 clamped."""
        tau = np.where(np.isfinite(tau), tau, 0.0)
        return np.clip(tau, self.lower, self.upper)


class Plant:
    """One vessel's true dynamics: ``step(tau)`` advances one control period.

    Parameters
    ----------
    params: the vessel's M and D.
    state0: initial state [x, y, psi, u, v, r].
    disturbance: w(t) in [N, N, N m].
    period: control period h [s].
    substeps: RK4 steps per period (0.2 s / 10 = 0.02 s by default).
    limits: thrust limits applied to every command.
    t0: initial simulation time [s].
    """

    def __init__(self, params: VesselParams, state0: np.ndarray, disturbance: Disturbance | None = None,
                 period: float = 0.2, substeps: int = 10, limits: ThrustLimits | None = None,
                 t0: float = 0.0) -> None:
        if period <= 0 or substeps < 1:
            raise ValueError("period must be > 0 and substeps >= 1")
        self.params = params
        self.state = np.array(state0, dtype=float).reshape(NX)
        self.disturbance = disturbance if disturbance is not None else SinusoidalDisturbance()
        self.period = float(period)
        self.substeps = int(substeps)
        self.limits = limits if limits is not None else ThrustLimits()
        self.t0 = float(t0)
        self.t = self.t0
        self.k = 0

    def disturbance_now(self) -> np.ndarray:
        """w(t) at the current time [N, N, N m]."""
        return self.disturbance(self.t)

    def step(self, tau: np.ndarray) -> np.ndarray:
        """Apply ``tau`` (clamped) for one period; return the new state."""
        tau = self.limits.clamp(np.asarray(tau, dtype=float))
        dt = self.period / self.substeps
        x = self.state
        t = self.t
        p, w = self.params, self.disturbance
        for _ in range(self.substeps):
            k1 = dynamics(p, x, tau, w(t))
            k2 = dynamics(p, x + 0.5 * dt * k1, tau, w(t + 0.5 * dt))
            k3 = dynamics(p, x + 0.5 * dt * k2, tau, w(t + 0.5 * dt))
            k4 = dynamics(p, x + dt * k3, tau, w(t + dt))
            x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            t += dt
        self.k += 1
        # Time from the step count, so that long runs do not accumulate rounding.
        self.t = self.t0 + self.k * self.period
        self.state = x
        return x.copy()
