"""Inter-vessel collision avoidance (section 3.6, notes §10).

The printed branches compare an angle with itself; this implements their intent, that
a follower closing on a neighbour is steered so that the relative velocity no longer
points at it, and returns to the formation reference once clear:

- Trigger: as printed, a neighbour within D_safe and closing; and, because two
  followers closing at 3-4 m/s cross D_safe within one control period, a closest point
  of approach (straight-line extrapolation of both velocities) nearer than the
  clearance 2 D_safe within ``horizon_s``.
- Response: the position controller 2 tracks is pushed away from where the neighbour
  will be at the closest approach, by the missing clearance, at a bounded rate. Both
  vessels of a pair push apart. The printed response, turning the desired heading to
  the line of sight +-pi/2, makes the MPC's heading error jump by up to 2.6 rad; this
  hull is open-loop unstable in yaw at speed, and measured, it spun and the formation
  diverged (docs/design.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usv_plant_sim.vessel_model import rotation


@dataclass(frozen=True)
class CollisionAvoidanceConfig:
    enabled: bool = True
    """Section 3.6 on."""
    d_safe: float = 1.5
    """D_safe [m]; the paper gives no value: 1.5 m is about 1.2 lengths of this 1.255 m hull.
    A closest approach nearer than 2 D_safe within ``horizon_s`` triggers avoidance."""
    horizon_s: float = 8.0
    """How far ahead a closest point of approach counts as a threat [s]."""
    max_offset: float = 4.0
    """Largest displacement of the tracked position [m]."""
    offset_rate: float = 0.4
    """Largest change of that displacement per control step [m]."""

    def __post_init__(self) -> None:
        if not (self.d_safe > 0 and self.horizon_s >= 0 and self.max_offset > 0 and self.offset_rate > 0):
            raise ValueError("collision_avoidance: d_safe, max_offset and offset_rate must be positive, horizon_s >= 0")


def world_velocity(state: np.ndarray) -> np.ndarray:
    """[x', y'] of a vessel state [x, y, psi, u, v, r] [m/s]."""
    return rotation(state[2]) @ state[3:5]


def closest_approach(own: np.ndarray, neighbour: np.ndarray) -> tuple[float, float, float]:
    """(distance now, time of the closest approach >= 0, distance then) for straight-line motion."""
    rel = neighbour[:2] - own[:2]
    vrel = world_velocity(own) - world_velocity(neighbour)  # own velocity relative to the neighbour
    d = float(np.hypot(*rel))
    speed2 = float(vrel @ vrel)
    t_cpa = 0.0 if speed2 < 1e-12 else max(0.0, float(rel @ vrel) / speed2)
    d_cpa = float(np.hypot(*(rel - vrel * t_cpa)))
    return d, t_cpa, d_cpa


def miss_vector(own: np.ndarray, neighbour: np.ndarray, t_cpa: float) -> np.ndarray:
    """From own position to the neighbour's at the closest approach (straight lines)."""
    rel = neighbour[:2] - own[:2]
    vrel = world_velocity(own) - world_velocity(neighbour)
    return rel - vrel * t_cpa


class CollisionAvoidance:
    """Per follower: ``step(own, neighbours) -> offset`` of the tracked position [m].

    For every neighbour whose closest approach within ``horizon_s`` is nearer than
    ``clearance`` = 2 D_safe (or that is already within D_safe and closing), the target
    controller 2 tracks is pushed away from where the neighbour will be at the closest
    approach, by the missing clearance (capped at ``max_offset``); head-on, to
    starboard. Both vessels of a pair push apart. The offset changes by at most
    ``offset_rate`` per step, so the tracked target never jumps: the real hull is open-loop
    unstable in yaw at speed and a jump in its target is what makes it spin (notes,
    pitfalls). With no threat the offset decays back to zero at the same rate.
    """

    def __init__(self, config: CollisionAvoidanceConfig) -> None:
        self.config = config
        self.offset = np.zeros(2)

    def step(self, own: np.ndarray, neighbours: list[np.ndarray]) -> np.ndarray:
        cfg = self.config
        want = np.zeros(2)
        if cfg.enabled:
            clearance = 2.0 * cfg.d_safe
            for nb in neighbours:
                d, t_cpa, d_cpa = closest_approach(own, nb)
                if t_cpa <= 0.0 or t_cpa > cfg.horizon_s or d_cpa >= clearance:
                    continue
                miss = miss_vector(own, nb, t_cpa)
                norm = float(np.hypot(*miss))
                if norm > 1e-6:
                    away = -miss / norm
                else:  # head-on: to starboard of the line of sight
                    los = (nb[:2] - own[:2]) / max(d, 1e-9)
                    away = np.array([los[1], -los[0]])
                want += away * (clearance - d_cpa)
            size = float(np.hypot(*want))
            if size > cfg.max_offset:
                want *= cfg.max_offset / size
        change = want - self.offset
        size = float(np.hypot(*change))
        if size > cfg.offset_rate:
            change *= cfg.offset_rate / size
        self.offset = self.offset + change
        return self.offset.copy()

    @property
    def active(self) -> bool:
        return bool(np.any(self.offset != 0.0))
