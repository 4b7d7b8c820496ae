"""In-process formation simulator: every vessel's plant and controller in one loop.

Per step k (t_k = k h), exactly as the distributed run does it over DDS:

1. each plant's state at t_k is "measured" (heading through the quaternion);
2. the leader steps on its own state and produces the formation frame;
3. each follower steps on its state, the frame and its neighbours' states;
4. each plant advances to t_{k+1} under the thrust it was sent.

The objects are the same ones the ROS nodes wrap (``Plant``, ``LeaderController``,
``FollowerController``), built by the same functions, so a lockstep ``run`` gives the
same numbers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from usv_formation_msgs_py.frames import measured_heading
from usv_plant_sim.plant import Plant

from .follower import FollowerController
from .leader import LeaderController
from .metrics import MetricSettings
from .scenario import Scenario, VesselSpec
from .step_record import StepRecord, timeseries_row
from .timeseries import Timeseries


def build_plant(scenario: Scenario, vessel: VesselSpec) -> Plant:
    return Plant(scenario.model_of(vessel), vessel.state0, scenario.disturbance,
                 period=scenario.control_period_s, substeps=scenario.plant.substeps,
                 limits=scenario.limits.thrust)


def build_leader(scenario: Scenario) -> LeaderController:
    v = scenario.leader
    return LeaderController(scenario.model_of(v), scenario.dual_mpc_config("leader"), scenario.formation_config(),
                            scenario.path, measured_state(v.state0))


def build_follower(scenario: Scenario, vessel: VesselSpec) -> FollowerController:
    return FollowerController(scenario.model_of(vessel), scenario.dual_mpc_config("follower"), vessel.offset,
                              scenario.controller.collision_avoidance, measured_state(vessel.state0))


def measured_state(state: np.ndarray) -> np.ndarray:
    """The state as a controller receives it: heading through the quaternion."""
    out = np.array(state, dtype=float)
    out[2] = measured_heading(float(out[2]))
    return out


def received_frame(frame: np.ndarray) -> np.ndarray:
    """The formation frame as followers receive it: heading through the quaternion."""
    out = np.array(frame, dtype=float)
    out[2] = measured_heading(float(out[2]))
    return out


def metric_settings(scenario: Scenario) -> MetricSettings:
    lim = scenario.limits
    return MetricSettings(
        scenario=scenario.name, duration_s=scenario.duration_s, control_period_s=scenario.control_period_s,
        d_safe_m=scenario.controller.collision_avoidance.d_safe, observer=scenario.controller.observer,
        steady_after_s=scenario.metrics.steady_after_s, converged_below_m=scenario.metrics.converged_below_m,
        tau_min=(lim.tau_u[0], lim.tau_r[0]), tau_max=(lim.tau_u[1], lim.tau_r[1]),
        dtau_min=(-lim.dtau[0], -lim.dtau[1]), dtau_max=lim.dtau)


@dataclass
class SimulationResult:
    timeseries: Timeseries
    steps: int
    wall_s: float


class FormationSimulation:
    """``run(progress)`` simulates ``scenario.steps`` control steps and returns the table."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.plants = {v.id: build_plant(scenario, v) for v in scenario.vessels}
        self.leader = build_leader(scenario)
        self.followers = {v.id: build_follower(scenario, v) for v in scenario.followers}

    def run(self, progress: Callable[[int, int], None] | None = None) -> Timeseries:
        sc = self.scenario
        table = Timeseries()
        leader_id = sc.leader.id
        for k in range(sc.steps):
            states = {vid: measured_state(p.state) for vid, p in self.plants.items()}
            disturbance = {vid: p.disturbance_now() for vid, p in self.plants.items()}
            lead = self.leader.step(states[leader_id])
            frame = received_frame(lead.frame)
            commands = {leader_id: lead.control.tau}
            records = {leader_id: StepRecord.from_output(lead.control, lead.source)}
            for v in sc.followers:
                neighbours = [s for vid, s in states.items() if vid != v.id]
                out = self.followers[v.id].step(states[v.id], frame, neighbours)
                commands[v.id] = out.control.tau
                records[v.id] = StepRecord.from_output(out.control, lead.source)
            for v in sc.vessels:
                tau = self.plants[v.id].limits.clamp(commands[v.id])
                table.append(timeseries_row(sc, v, k, states[v.id], tau, states[leader_id], records[v.id],
                                            disturbance[v.id]))
            for vid, plant in self.plants.items():
                plant.step(commands[vid])
            if progress is not None:
                progress(k + 1, sc.steps)
        return table
