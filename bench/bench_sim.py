"""Benchmark of the in-process Case I simulation loop (issue 2: under 2 s wall).

Times ``FormationSimulation(scenario).run()`` (1000 steps x 3 vessels: plants,
controllers, timeseries rows), i.e. what ``usv-formation sim`` reports as "wall",
excluding scenario loading and the analysis (metrics, figures, report). Prints the
median and spread of ``--runs`` runs, the per-vessel-step share, and as a baseline
measured in the same run the plants alone (every plant stepped 1000 times under
the first run's recorded thrust), with ``os.cpu_count()`` and library versions.

Run: ``.venv/bin/python bench/bench_sim.py [--runs 3] [--scenario PATH]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from usv_formation_control.scenario import load_scenario
from usv_formation_control.simulator import FormationSimulation, build_plant

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 2.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "case1_sinusoid.yaml"))
    args = parser.parse_args()

    print(f"python {platform.python_version()}, os.cpu_count() = {os.cpu_count()}, numpy {version('numpy')}, "
          f"scipy {version('scipy')}, daqp {version('daqp')}")
    scenario = load_scenario(args.scenario)
    walls, table = [], None
    for _ in range(args.runs):
        sim = FormationSimulation(scenario)
        t0 = time.perf_counter()
        table = sim.run()
        walls.append(time.perf_counter() - t0)

    # Baseline: the plants alone under the recorded (clamped) thrust.
    plants = {v.id: build_plant(scenario, v) for v in scenario.vessels}
    commands = _recorded_thrust(table, scenario)
    t0 = time.perf_counter()
    for k in range(scenario.steps):
        for vid, plant in plants.items():
            plant.step(commands[vid][k])
    plant_wall = time.perf_counter() - t0

    med = statistics.median(walls)
    n_vessel_steps = scenario.steps * len(scenario.vessels)
    print(f"{scenario.name}: {scenario.steps} steps x {len(scenario.vessels)} vessels, {args.runs} runs")
    print(f"simulation loop wall [s]: median {med:.3f}  min {min(walls):.3f}  max {max(walls):.3f}  "
          f"({1e6 * med / n_vessel_steps:.0f} us per vessel step)")
    print(f"plants alone (baseline) [s]: {plant_wall:.3f}  -> loop / plants = {med / plant_wall:.2f}")
    print(f"target (issue 2): loop < {TARGET_S:.1f} s: {'met' if med < TARGET_S else 'NOT met'}")


def _recorded_thrust(table, scenario) -> dict[str, list]:
    """Per vessel, the applied thrust of each step from the timeseries table."""
    out: dict[str, list] = {v.id: [] for v in scenario.vessels}
    for vid, tu, tr in zip(table.columns["vessel"], table.columns["tau_u"], table.columns["tau_r"]):
        out[vid].append(np.array([tu, tr]))
    return out


if __name__ == "__main__":
    main()
