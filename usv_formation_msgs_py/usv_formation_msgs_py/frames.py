"""Frame and time conventions shared by the plant, the controllers and the messages.

- Planar world frame ``world`` (REP 103): x, y [m], heading psi [rad] counter-clockwise
  from x. A heading travels in messages as a unit quaternion about z; ``yaw_to_quaternion``
  and ``quaternion_to_yaw`` are the only conversions, used by the message layer *and* the
  in-process simulator, so both hand the controllers bit-identical numbers.
- Time: a run advances in control steps of period h; step k happens at t_k = k h.
  Stamps travel as integer nanoseconds; ``step_of`` recovers k from a stamp.
"""

from __future__ import annotations

import math

NS_PER_S = 1_000_000_000


def yaw_to_quaternion(psi: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by psi [rad] about the world z axis."""
    half = 0.5 * psi
    return (0.0, 0.0, math.sin(half), math.cos(half))


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw [rad] in (-pi, pi] of a unit quaternion (the z rotation of a planar pose)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def measured_heading(psi: float) -> float:
    """Heading as a controller receives it: through the quaternion, so wrapped."""
    return quaternion_to_yaw(*yaw_to_quaternion(psi))


def time_to_ns(t: float) -> int:
    """Simulation time [s] -> integer nanoseconds of a stamp."""
    return int(round(t * NS_PER_S))


def step_of(stamp_ns: int, period: float) -> int:
    """Step index k of a stamp, for a run with control period ``period`` [s]."""
    return int(round(stamp_ns / (period * NS_PER_S)))


def step_time(k: int, period: float) -> float:
    """t_k = k h [s]: the one way every component computes the time of step k."""
    return k * period
