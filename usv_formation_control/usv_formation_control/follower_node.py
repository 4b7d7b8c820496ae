"""ROS 2 node of one formation follower: a thin adapter around ``FollowerController``.

``ros2 run usv_formation_control follower_node --ros-args -r __ns:=/usv1 -r __node:=follower
--params-file params/usv1_follower.yaml``

Graph (interfaces.md; own names relative to the vessel's namespace):

- subscribes ``odom`` (own plant), ``/formation/reference`` (the leader's frame, eq. 32 /
  34) and ``/<id>/odom`` of every vessel in ``neighbours`` (collision avoidance, section 3.6);
- publishes ``thrust``, ``virtual_odom`` and ``status`` (``<id>/controller``, whose
  ``ref_source`` is the reference's source: 0 virtual leader, 1 leader) stamped t_k, and a
  ``waiting`` status with matched endpoint counts before its first step (see leader_node).

Synchronisation: step k is computed only when the own odometry, the reference and every
neighbour's odometry stamped t_k are all in; samples are buffered by stamp, so the result
does not depend on the order or timing of their arrival (the in-process simulator's step,
exactly). Steps are taken in order; if a later step is complete while an earlier one is
not (a lost sample, possible only in realtime), the earlier ones are skipped and counted
(``skipped_steps``). Every sample is validated as in the leader; a rejected one is counted
and never used.

Parameters: the fields of ``node_config.FollowerNodeConfig``; a wrong one exits with 2.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from rclpy.qos import QoSProfile
from usv_formation_msgs_py import conversions as cv
from usv_formation_msgs_py import qos, topics, validation
from usv_formation_msgs_py.frames import step_of
from usv_formation_msgs_py.parameters import ParameterError

from .leader import SOURCE_NAMES
from .leader_node import ControllerNodeBase, run_node
from .node_config import FollowerNodeConfig, NodeConfigError, stamp_of_step

INPUT_DEPTH = 1000
"""Reader history of the follower's inputs. The leader is not held back by the followers
(its plant waits only for its own thrust) and may run many steps ahead; a deep reader
queue keeps those samples while this node computes (qos.DATA's writer side is unchanged)."""


def _input_qos() -> QoSProfile:
    d = qos.DATA
    return QoSProfile(reliability=d.reliability, history=d.history, depth=INPUT_DEPTH, durability=d.durability)


class FollowerNode(ControllerNodeBase):
    """One follower; several nodes can share one executor (in-process tests)."""

    config_class = FollowerNodeConfig

    def __init__(self, node_name: str = "follower", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        if self.config.dry_run:
            return
        cfg = self.config
        if self.vessel_id in cfg.neighbours:
            raise ParameterError(f"parameter 'neighbours' must not contain the vessel itself ({self.vessel_id!r})")
        try:
            self.controller = cfg.build_controller(self.vessel_id)
        except (NodeConfigError, ValueError) as exc:
            raise ParameterError(f"inconsistent parameters: {exc}") from None
        self.next_k = 0
        self._own: dict[int, np.ndarray] = {}
        self._ref: dict[int, tuple[np.ndarray, int]] = {}
        self._nb: dict[str, dict[int, np.ndarray]] = {n: {} for n in cfg.neighbours}
        self._create_outputs()
        deep = _input_qos()
        self.odom_sub = self._subscription(cv.Odometry, topics.ODOM_RELATIVE, self._on_own, deep)
        self.reference_sub = self._subscription(cv.MultiDOFJointTrajectory, topics.FORMATION_REFERENCE,
                                                self._on_reference, deep)
        self.neighbour_subs = [
            self._subscription(cv.Odometry, topics.odom(n), lambda msg, n=n: self._on_neighbour(n, msg), deep)
            for n in cfg.neighbours]
        self.get_logger().info(
            f"follower {self.vessel_id}: offset {list(cfg.offset)} m, leader {cfg.leader_id}, "
            f"neighbours {list(cfg.neighbours)}, h = {self.h} s")

    # --- inputs -------------------------------------------------------------------------
    def _on_own(self, msg) -> None:
        sample = self.check_odometry("odom", msg)
        if sample is not None:
            self._store(self._own, *sample)

    def _on_neighbour(self, vessel_id: str, msg) -> None:
        sample = self.check_odometry(topics.odom(vessel_id), msg)
        if sample is not None:
            self._store(self._nb[vessel_id], *sample)

    def _on_reference(self, msg) -> None:
        source = topics.FORMATION_REFERENCE
        try:
            stamp_ns, frame, name = cv.msg_to_reference(msg)
        except cv.MessageFormatError as exc:
            self.reject(source, str(exc))
            return
        reason = (validation.check_finite(frame, "reference frame")
                  or validation.check_unit_quaternion(cv.reference_quaternion(msg))
                  or self.check_stamp(source, stamp_ns))
        if reason is not None:
            self.reject(source, reason)
            return
        self._last_stamp[source] = stamp_ns
        self._store(self._ref, stamp_ns, (frame, SOURCE_NAMES.index(name)))

    def _store(self, buffer: dict, stamp_ns: int, value: Any) -> None:
        k = step_of(stamp_ns, self.h)
        if k < self.next_k:
            return  # a step already taken (or skipped): nothing to do with it
        buffer[k] = value
        if len(buffer) > self.config.max_pending_steps:
            del buffer[min(buffer)]
        self._advance(k)

    # --- stepping -----------------------------------------------------------------------
    def complete(self, k: int) -> bool:
        """All inputs of step k are in."""
        return k in self._own and k in self._ref and all(k in b for b in self._nb.values())

    def _advance(self, newest: int) -> None:
        if not self.complete(self.next_k):
            if newest > self.next_k and self.complete(newest):
                self.skipped_steps += newest - self.next_k
                self.get_logger().warning(f"steps {self.next_k}..{newest - 1} incomplete; continuing at {newest}")
                self.next_k = newest
            else:
                return
        while self.complete(self.next_k):
            self._step(self.next_k)
            self.next_k += 1
        self._prune()

    def _prune(self) -> None:
        for buffer in (self._own, self._ref, *self._nb.values()):
            for k in [k for k in buffer if k < self.next_k]:
                del buffer[k]

    def _step(self, k: int) -> None:
        self.mark_running()
        state = self._own[k]
        frame, source = self._ref[k]
        neighbours = [self._nb[n][k] for n in self.config.neighbours]
        stamp_ns = stamp_of_step(k, self.h)
        t0 = time.perf_counter()
        out = self.controller.step(state, frame, neighbours)
        compute_ms = 1e3 * (time.perf_counter() - t0)
        self.publish_step(stamp_ns, out.control, source, compute_ms, {"avoiding": int(bool(out.avoiding))})
        self.steps_done += 1
        self.last_step = k


def main(args: list[str] | None = None) -> int:
    """Console script ``follower_node``."""
    return run_node(FollowerNode, "follower_node", args)


if __name__ == "__main__":
    sys.exit(main())
