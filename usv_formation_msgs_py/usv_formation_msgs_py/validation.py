"""Checks of decoded message values; each returns a reason string, or None if acceptable.

Pure functions on numbers (no message types), so a node can reject a sample and say why
(``reason`` goes to the log and the status), and a test can call them without ROS.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

UNIT_QUATERNION_TOL = 1e-6
"""Allowed | |q| - 1 | of a heading quaternion."""


def check_finite(values: np.ndarray | Sequence[float], what: str) -> str | None:
    """Reject NaN or infinite entries."""
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = [i for i, v in enumerate(arr.reshape(-1)) if not math.isfinite(v)]
        return f"{what} has non-finite entries at {bad}: {arr.tolist()}"
    return None


def check_unit_quaternion(q: Sequence[float], tol: float = UNIT_QUATERNION_TOL) -> str | None:
    """Reject a quaternion (x, y, z, w) whose norm differs from 1 by more than ``tol``."""
    if len(q) != 4:
        return f"quaternion needs 4 entries, got {len(q)}"
    reason = check_finite(q, "quaternion")
    if reason is not None:
        return reason
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > tol:
        return f"quaternion norm {norm!r} differs from 1 by more than {tol}"
    return None


def check_stamp_increasing(stamp_ns: int, previous_ns: int | None) -> str | None:
    """Reject a stamp that is not strictly later than ``previous_ns`` (None: first sample)."""
    if previous_ns is not None and stamp_ns <= previous_ns:
        return f"stamp {stamp_ns} ns is not after the previous {previous_ns} ns"
    return None


def check_max_speed(state: np.ndarray, max_speed: float | None) -> str | None:
    """Reject a state [x, y, psi, u, v, r] whose speed sqrt(u^2 + v^2) exceeds ``max_speed`` [m/s]."""
    if max_speed is None:
        return None
    speed = math.hypot(float(state[3]), float(state[4]))
    if speed > max_speed:
        return f"speed {speed:.6g} m/s exceeds {max_speed:.6g} m/s"
    return None


def check_max_jump(position: Sequence[float], previous: Sequence[float] | None,
                   max_jump: float | None) -> str | None:
    """Reject a position [x, y] more than ``max_jump`` [m] away from ``previous``."""
    if max_jump is None or previous is None:
        return None
    jump = math.hypot(float(position[0]) - float(previous[0]), float(position[1]) - float(previous[1]))
    if jump > max_jump:
        return f"position jumped {jump:.6g} m (limit {max_jump:.6g} m)"
    return None


def check_state_sample(stamp_ns: int, state: np.ndarray, quaternion: Sequence[float] | None = None, *,
                       previous_ns: int | None = None, previous_state: np.ndarray | None = None,
                       max_speed: float | None = None, max_jump: float | None = None) -> str | None:
    """All checks of one odometry sample, in order; the first failure's reason or None."""
    checks = (
        lambda: check_finite(state, "state"),
        lambda: None if quaternion is None else check_unit_quaternion(quaternion),
        lambda: check_stamp_increasing(stamp_ns, previous_ns),
        lambda: check_max_speed(state, max_speed),
        lambda: check_max_jump(state[:2], None if previous_state is None else previous_state[:2], max_jump),
    )
    for check in checks:
        reason = check()
        if reason is not None:
            return reason
    return None
