"""Inter-vessel collision avoidance (section 3.6, notes §10).

The printed branches compare an angle with itself; this implements their intent. When
a neighbour is within D_safe and the two are closing (relative velocity towards each
other), the follower's desired heading is turned to the line of sight +-pi/2, on the
side nearer its current desired heading, so that its velocity carries it away from
the neighbour; the desired position is moved ahead along that heading at the desired
speed. Once clear (farther than D_safe or opening), the formation reference returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from usv_plant_sim.vessel_model import rotation, wrap_angle

from .reference import ReferencePoint


@dataclass(frozen=True)
class CollisionAvoidanceConfig:
    enabled: bool = True
    d_safe: float = 2.0
    """D_safe [m]: closer than this and closing triggers avoidance."""
    lookahead_s: float = 2.0
    """How far ahead the avoidance reference is placed [s of travel at the desired speed]."""

    def __post_init__(self) -> None:
        if not (self.d_safe > 0 and self.lookahead_s > 0):
            raise ValueError("collision_avoidance.d_safe and lookahead_s must be positive")


def world_velocity(state: np.ndarray) -> np.ndarray:
    return rotation(state[2]) @ state[3:5]


def avoidance_heading(own: np.ndarray, neighbour: np.ndarray, preferred: float) -> float:
    """Line-of-sight angle +-pi/2 (away from the neighbour), the side nearer ``preferred``."""
    los = math.atan2(neighbour[1] - own[1], neighbour[0] - own[0])
    candidates = (los + 0.5 * math.pi, los - 0.5 * math.pi)
    return min(candidates, key=lambda c: abs(wrap_angle(c - preferred)))


def closest_threat(own: np.ndarray, neighbours: list[np.ndarray], d_safe: float) -> np.ndarray | None:
    """The nearest neighbour within d_safe that is closing, or None."""
    best, best_d = None, math.inf
    v_own = world_velocity(own)
    for nb in neighbours:
        rel = nb[:2] - own[:2]
        d = float(np.hypot(*rel))
        closing = float((v_own - world_velocity(nb)) @ rel) > 0.0
        if d <= d_safe and closing and d < best_d:
            best, best_d = nb, d
    return best


def avoid(config: CollisionAvoidanceConfig, own: np.ndarray, ref: ReferencePoint,
          neighbours: list[np.ndarray]) -> tuple[ReferencePoint, bool]:
    """The reference to track this step and whether avoidance is active."""
    if not config.enabled or not neighbours:
        return ref, False
    threat = closest_threat(own, neighbours, config.d_safe)
    if threat is None:
        return ref, False
    psi = avoidance_heading(own, threat, ref.state[2])
    speed = max(ref.state[3], own[3], 0.5)
    psi = ref.state[2] + wrap_angle(psi - ref.state[2])  # keep the reference heading continuous
    ahead = own[:2] + speed * config.lookahead_s * np.array([math.cos(psi), math.sin(psi)])
    state = np.array([ahead[0], ahead[1], psi, speed, 0.0, 0.0])
    return ReferencePoint(state, ref.thrust.copy()), True
