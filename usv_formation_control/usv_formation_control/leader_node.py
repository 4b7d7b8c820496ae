"""ROS 2 node of the formation leader: a thin adapter around ``LeaderController``.

``ros2 run usv_formation_control leader_node --ros-args -r __ns:=/usv0 -r __node:=leader
--params-file params/usv0_leader.yaml``

Graph (interfaces.md; own names relative, so ``-r __ns:=/<id>`` places them):

- subscribes ``odom`` (nav_msgs/Odometry, the plant's state at t_k);
- publishes, per sample, all stamped with that sample's stamp t_k: ``thrust``
  (geometry_msgs/WrenchStamped, tau of eq. 3), ``/formation/reference``
  (trajectory_msgs/MultiDOFJointTrajectory, the frame of eq. 32 / 34; its heading travels
  as a quaternion, which the in-process simulator reproduces), ``virtual_odom`` (nav_msgs/Odometry, the virtual USV of eq. 7) and
  ``status`` (diagnostic_msgs/DiagnosticArray ``<id>/controller``: the ``StepRecord``
  key-values plus ``state``, ``step``, ``compute_ms``, ``rejected_samples``, ...).
- Before its first sample it publishes a ``waiting`` status every
  ``waiting_status_period_s`` (wall) with the matched counts of each endpoint
  (``pub.<topic>`` = matched subscriptions of a publisher, ``sub.<topic>`` = matched
  publishers of a subscription): the orchestrator starts time only once every link of the
  graph is matched.

Time comes only from the samples' stamps: step k is computed when the sample stamped
t_k = k h arrives, so lockstep results do not depend on message timing. Each sample is
validated (finite, unit quaternion, increasing stamp on the control grid, speed and jump
bounds); a bad one is rejected, logged and counted (``rejected_samples``).

Parameters: the fields of ``node_config.LeaderNodeConfig`` (declared with descriptors);
a wrong one ends the node with exit code 2 and a message naming it and its allowed range.
This module also holds what the follower node shares (``ControllerNodeBase``, ``run_node``).
"""

from __future__ import annotations

import signal
import sys
import time
from typing import Any, Callable

import numpy as np
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from usv_formation_msgs_py import conversions as cv
from usv_formation_msgs_py import qos, topics, validation
from usv_formation_msgs_py.frames import step_of
from usv_formation_msgs_py.parameters import ParameterError, dataclass_to_params_yaml, declare_dataclass, resolve_vessel_id

from .leader import SOURCE_NAMES
from .node_config import LeaderNodeConfig, NodeConfigError, stamp_of_step
from .step_record import StepRecord

NODE_KIND = "controller"
"""DiagnosticStatus name suffix of both controllers: ``<id>/controller``."""
HEARTBEAT_PERIOD_S = 1.0
"""Steady-clock period [s] of the heartbeat status (issue 5): a controller that has published
no status for this long (waiting for inputs in lockstep, or done) publishes one with
``state: idle``, so that the orchestrator's HeartbeatMonitor can tell a healthy node that
waits from a hung one. Analysis reads only ``state: running`` statuses, so heartbeats change
no result."""
IDLE = "idle"


class ControllerNodeBase(Node):
    """What the leader and follower nodes share: parameters, vessel id, the per-step
    outputs, input checks and the waiting status. Subclasses create their subscriptions."""

    config_class: type = LeaderNodeConfig

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        try:
            self.config = declare_dataclass(self, self.config_class)
        except NodeConfigError as exc:  # a cross-field check of the config (names the parameter)
            raise ParameterError(str(exc)) from None
        # A dry run only shows the parameters: it needs no vessel id.
        self.vessel_id = self.config.vessel_id if self.config.dry_run else resolve_vessel_id(self, self.config.vessel_id)
        self.h = self.config.control_period_s
        self.state = "waiting"
        self.steps_done = 0
        self.rejected = 0
        self.skipped_steps = 0
        self.last_step: int | None = None
        self._last_stamp: dict[str, int] = {}
        self._last_state: dict[str, np.ndarray] = {}
        self._endpoints: list[tuple[str, Callable[[], int]]] = []
        self._outputs: list[Any] = []
        self._last_status_wall = time.monotonic()
        self.heartbeats = 0
        self.thrust_guarded = 0
        """Commands replaced before publishing: non-finite -> [0, 0], beyond the limits -> clamped."""

    # --- set-up -------------------------------------------------------------------------
    def dry_run_text(self) -> str:
        """The parameters as a ``--params-file`` (printed by ``dry_run``)."""
        return dataclass_to_params_yaml({self.get_fully_qualified_name(): self.config})

    def _create_outputs(self) -> None:
        self.thrust_pub = self._publisher(cv.WrenchStamped, topics.THRUST_RELATIVE, qos.DATA)
        self.virtual_pub = self._publisher(cv.Odometry, topics.VIRTUAL_ODOM_RELATIVE, qos.DATA)
        self.status_pub = self._publisher(cv.DiagnosticArray, topics.STATUS_RELATIVE, qos.STATUS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._waiting_timer = self.create_timer(self.config.waiting_status_period_s, self._publish_waiting,
                                                clock=steady)
        self._heartbeat_timer = self.create_timer(HEARTBEAT_PERIOD_S / 4, self._heartbeat, clock=steady)

    def _publisher(self, msg_type: type, name: str, profile) -> Any:
        pub = self.create_publisher(msg_type, name, profile)
        self._outputs.append(pub)
        self._endpoints.append((f"pub.{pub.topic_name}", pub.get_subscription_count))
        return pub

    def _subscription(self, msg_type: type, name: str, callback: Callable, profile) -> Any:
        sub = self.create_subscription(msg_type, name, callback, profile)
        self._endpoints.append((f"sub.{sub.topic_name}", sub.get_publisher_count))
        return sub

    # --- status -------------------------------------------------------------------------
    def endpoint_counts(self) -> dict[str, int]:
        """``pub.<topic>``: matched subscriptions; ``sub.<topic>``: matched publishers."""
        return {name: int(count()) for name, count in self._endpoints}

    def _common_values(self) -> dict[str, Any]:
        return {"state": self.state, "rejected_samples": self.rejected, "skipped_steps": self.skipped_steps,
                "thrust_guarded": self.thrust_guarded}

    def guard_thrust(self, tau: Any) -> np.ndarray:
        """The last check before a thrust is published (issue 5): a non-finite or malformed
        command becomes [0, 0], one beyond the thrust limits is clamped; both are counted
        (``thrust_guarded``) and logged at most once a second. A valid command is returned
        unchanged (same values), so lockstep results stay those of ``sim``."""
        arr = np.asarray(tau, dtype=float).reshape(-1)
        limits = self.config.limits.thrust
        if arr.shape != (2,) or not np.all(np.isfinite(arr)):
            self.thrust_guarded += 1
            self.get_logger().error(f"controller produced thrust {arr.tolist()}: publishing [0, 0] "
                                    f"({self.thrust_guarded} guarded so far)", throttle_duration_sec=1.0)
            return np.zeros(2)
        if np.any(arr < limits.lower) or np.any(arr > limits.upper):
            self.thrust_guarded += 1
            clamped = limits.clamp(arr)
            self.get_logger().error(f"controller produced thrust {arr.tolist()} beyond the limits: publishing "
                                    f"{clamped.tolist()} ({self.thrust_guarded} guarded so far)",
                                    throttle_duration_sec=1.0)
            return clamped
        return arr

    def _publish_waiting(self) -> None:
        if self.state != "waiting":
            self._waiting_timer.cancel()
            return
        values = {**self._common_values(), **self.endpoint_counts()}
        self._last_status_wall = time.monotonic()
        self.status_pub.publish(cv.status_to_msg(None, self.vessel_id, NODE_KIND, cv.OK, "waiting for the first sample",
                                                 values, stamp_ns=0))

    def _heartbeat(self) -> None:
        """A ``state: idle`` status when none was published for HEARTBEAT_PERIOD_S (steady clock)."""
        if self.state == "waiting" or time.monotonic() - self._last_status_wall < HEARTBEAT_PERIOD_S:
            return  # the waiting status (or the per-step status) is the heartbeat
        last = -1 if self.last_step is None else int(self.last_step)
        values = {**self._common_values(), "state": IDLE, "last_step": last, "heartbeat": 1}
        self._last_status_wall = time.monotonic()
        self.heartbeats += 1
        self.status_pub.publish(cv.status_to_msg(
            None, self.vessel_id, NODE_KIND, cv.OK, f"alive, waiting for the inputs of step {last + 1}", values,
            stamp_ns=stamp_of_step(max(last, 0), self.h)))

    def publish_step(self, stamp_ns: int, control, ref_source: int, compute_ms: float,
                     extra: dict[str, Any] | None = None) -> None:
        """thrust (first: the plant waits for it), virtual_odom and status of one step."""
        vid = self.vessel_id
        self.thrust_pub.publish(cv.thrust_to_wrench(None, self.guard_thrust(control.tau), vid, stamp_ns=stamp_ns))
        self.publish_extra(stamp_ns)
        self.virtual_pub.publish(cv.virtual_to_odometry(None, control.virtual_state, control.virtual_input, vid,
                                                        stamp_ns=stamp_ns))
        values: dict[str, Any] = dict(StepRecord.from_output(control, ref_source).as_status_values())
        values.update(self._common_values())
        values.update({"step": step_of(stamp_ns, self.h), "compute_ms": float(compute_ms),
                       "solver_status": str(control.status)})
        if extra:
            values.update(extra)
        ok = bool(control.solver_ok)
        self._last_status_wall = time.monotonic()
        self.status_pub.publish(cv.status_to_msg(
            None, vid, NODE_KIND, cv.OK if ok else cv.WARN,
            "running" if ok else f"solver: {control.status}", values, stamp_ns=stamp_ns))

    def publish_extra(self, stamp_ns: int) -> None:
        """Hook for outputs between thrust and virtual_odom (the leader's reference)."""

    # --- input checks -------------------------------------------------------------------
    def reject(self, source: str, reason: str) -> None:
        self.rejected += 1
        self.get_logger().warning(f"rejected sample from {source}: {reason} ({self.rejected} so far)",
                                  throttle_duration_sec=1.0)

    def check_stamp(self, source: str, stamp_ns: int) -> str | None:
        """Strictly increasing per source and on the control grid t_k = k h."""
        reason = validation.check_stamp_increasing(stamp_ns, self._last_stamp.get(source))
        if reason is not None:
            return reason
        if stamp_ns != stamp_of_step(step_of(stamp_ns, self.h), self.h):
            return f"stamp {stamp_ns} ns is not on the control grid k * {self.h} s"
        return None

    def check_odometry(self, source: str, msg) -> tuple[int, np.ndarray] | None:
        """Decoded (stamp, state) of an odometry sample, or None after rejecting it."""
        stamp_ns, state = cv.odometry_to_state(msg)
        cfg = self.config
        reason = validation.check_state_sample(
            stamp_ns, state, cv.odometry_quaternion(msg), previous_ns=None,
            previous_state=self._last_state.get(source),
            max_speed=cfg.max_speed or None, max_jump=cfg.max_jump or None) or self.check_stamp(source, stamp_ns)
        if reason is not None:
            self.reject(source, reason)
            return None
        self._last_stamp[source] = stamp_ns
        self._last_state[source] = state
        return stamp_ns, state

    def mark_running(self) -> None:
        if self.state == "waiting":
            self.state = "running"
            self._waiting_timer.cancel()
            self.get_logger().info("first sample: running")

    def flush(self, timeout_s: float = 2.0) -> None:
        """Wait until every subscriber acknowledged what was published (bounded), so that
        stopping a node right after its last step does not lose the recorder's copy."""
        deadline = time.monotonic() + timeout_s
        for pub in self._outputs:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            try:
                pub.wait_for_all_acked(Duration(seconds=left))
            except Exception:  # noqa: BLE001 (context already shut down: nothing to wait for)
                break


class LeaderNode(ControllerNodeBase):
    """The leader; several nodes can share one executor (in-process tests)."""

    config_class = LeaderNodeConfig

    def __init__(self, node_name: str = "leader", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        if self.config.dry_run:
            return
        try:
            self.controller = self.config.build_controller(self.vessel_id)
        except (NodeConfigError, ValueError) as exc:
            raise ParameterError(f"inconsistent parameters: {exc}") from None
        self._create_outputs()
        self.reference_pub = self._publisher(cv.MultiDOFJointTrajectory, topics.FORMATION_REFERENCE, qos.DATA)
        self.odom_sub = self._subscription(cv.Odometry, topics.ODOM_RELATIVE, self._on_odom, qos.DATA)
        self._out = None
        self.get_logger().info(
            f"leader {self.vessel_id}: h = {self.h} s, path {self.config.path.type}, "
            f"solver {self.config.controller.qp_solver}")

    def _on_odom(self, msg) -> None:
        sample = self.check_odometry("odom", msg)
        if sample is None:
            return
        stamp_ns, state = sample
        k = step_of(stamp_ns, self.h)
        if k > self.controller.k:
            # A sample went missing (realtime): evaluate the reference at the sample's time.
            self.skipped_steps += k - self.controller.k
            self.get_logger().warning(f"samples {self.controller.k}..{k - 1} missing; continuing at step {k}")
            self.controller.k = k
        self.mark_running()
        t0 = time.perf_counter()
        self._out = out = self.controller.step(state)
        compute_ms = 1e3 * (time.perf_counter() - t0)
        self.publish_step(stamp_ns, out.control, out.source, compute_ms)
        self.steps_done += 1
        self.last_step = k

    def publish_extra(self, stamp_ns: int) -> None:
        out = self._out
        self.reference_pub.publish(cv.reference_to_msg(None, out.frame, SOURCE_NAMES[out.source], stamp_ns=stamp_ns))


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def run_node(node_factory: Callable[[], ControllerNodeBase], prog: str, args: list[str] | None = None) -> int:
    """Jazzy main: init, spin, ``finally`` flush + destroy + try_shutdown.

    rclpy's own signal handlers would shut the context down before ``finally`` runs,
    and an acknowledged flush needs a live context: SIGINT and SIGTERM raise
    KeyboardInterrupt out of a ``spin_once`` loop instead. Exit 0 on a signal or dry run,
    2 on a bad parameter.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _raise_interrupt)
    signal.signal(signal.SIGTERM, _raise_interrupt)
    node: ControllerNodeBase | None = None
    code = 0
    try:
        node = node_factory()
        if node.config.dry_run:
            print(node.dry_run_text(), end="", flush=True)
            return 0
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except ParameterError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if not node.config.dry_run:
                node.flush()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def main(args: list[str] | None = None) -> int:
    """Console script ``leader_node``."""
    return run_node(LeaderNode, "leader_node", args)


if __name__ == "__main__":
    sys.exit(main())
