"""Benchmark of the distributed run (``usv-formation run``, lockstep): speed, latency, memory.

1. Case I, 3 vessels, 7 processes (recorder, 3 plants, leader, 2 followers): real-time
   factor of the stepping phase (target >= 20: 200 simulated seconds in < 10 s of wall
   time), start-up (process launch to the connected graph) reported separately, per-step
   odometry-to-all-thrusts latency (median, p99) and per-vessel odometry-to-thrust latency,
   from the publish times recorded in the bag. Baseline measured in the same run: the
   in-process simulator (``FormationSimulation``) on the same scenario.
2. Scale: 1 leader + 9 followers (generated here from Case I: offsets on a widening V),
   lockstep, real-time factor (aim >= 5) and VmRSS per process (/proc, sampled when the
   last step is done).

``python bench/bench_distributed.py [--quick]`` (quick: 60 s Case I, 40 s scale).
"""

from __future__ import annotations

import argparse
import importlib.metadata as md
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def versions() -> str:
    names = ("ros-jazzy-rclpy", "ros-jazzy-rmw-fastrtps-cpp", "numpy", "scipy", "daqp", "mcap")
    out = []
    for n in names:
        try:
            out.append(f"{n} {md.version(n)}")
        except md.PackageNotFoundError:
            out.append(f"{n} ?")
    return ", ".join(out)


def scale_scenario(base, followers: int = 9):
    """Case I with ``followers`` followers on a V behind the leader, each starting 4 m behind
    its slot (slots at least 5 m apart, well outside D_safe)."""
    from usv_formation_control.scenario import VesselSpec

    lead = base.leader
    vessels = [lead]
    x0, y0 = lead.initial[0], lead.initial[1]
    for j in range(followers):
        rank, side = j // 2 + 1, (-1 if j % 2 == 0 else 1)
        lx, ly = (-5.0 * rank, side * 5.0 * rank) if j < followers - (followers % 2) else (-5.0 * (rank + 1), 0.0)
        vessels.append(VesselSpec(id=f"usv{j + 1}", role="follower", offset=(lx, ly),
                                  initial=(x0 + lx - 4.0, y0 + ly, 0.0, 0.0, 0.0)))
    return replace(base, name=f"case1_scale_{followers + 1}", vessels=vessels)


def run_distributed(scenario, out: Path):
    from usv_formation_control.bag.reader import open_bag
    from usv_formation_control.bag_timeseries import loop_timing, read_samples
    from usv_formation_control.orchestrator import RunOptions, run_scenario

    result = run_scenario(scenario, RunOptions(out=out, progress=False, timeout_s=120.0))
    if result.exit_code != 0:
        print(f"run failed ({result.exit_code}): {result.reason}", file=sys.stderr)
        sys.exit(1)
    timing = loop_timing(read_samples(open_bag(out / "bag"), scenario), scenario)
    return result, timing


def fmt_ms(s: dict) -> str:
    return f"median {s['median']:.2f} ms, p99 {s['p99']:.2f} ms, max {s['max']:.2f} ms"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (60 s Case I, 40 s scale)")
    args = parser.parse_args()
    from usv_formation_control.scenario import load_scenario
    from usv_formation_control.simulator import FormationSimulation

    print(f"os.cpu_count() = {os.cpu_count()}; {versions()}; Python {sys.version.split()[0]}")
    case1 = load_scenario(ROOT / "scenarios" / "case1_sinusoid.yaml",
                          ["duration_s=60"] if args.quick else [])
    with tempfile.TemporaryDirectory(prefix="bench_distributed_") as tmp:
        tmp = Path(tmp)
        # Baseline: the same scenario in one process.
        t0 = time.perf_counter()
        FormationSimulation(case1).run()
        sim_wall = time.perf_counter() - t0
        sim_rtf = case1.duration_s / sim_wall
        res, timing = run_distributed(case1, tmp / "case1")
        t = res.timings
        rtf = t["realtime_factor"]
        print(f"\n== Case I lockstep: {len(case1.vessels)} vessels, 7 processes, {case1.duration_s:.0f} s simulated")
        print(f"start-up (launch -> graph connected, plants started): {t['startup_s']:.2f} s")
        print(f"stepping: {t['stepping_s']:.2f} s wall -> real-time factor {rtf:.1f} (target >= 20)")
        print(f"baseline in-process sim: {sim_wall:.2f} s -> real-time factor {sim_rtf:.1f}; "
              f"distributed / in-process wall time = {t['stepping_s'] / sim_wall:.2f}")
        print(f"shutdown {t['shutdown_s']:.2f} s; total incl. analysis {t['total_s']:.2f} s")
        print(f"odometry -> all thrusts per step: {fmt_ms(timing['odom_to_all_thrusts_ms'])}")
        for vid, s in timing["odom_to_thrust_ms"].items():
            print(f"  {vid} odometry -> thrust: {fmt_ms(s)}")
        print(f"plant sample period: {fmt_ms(timing['period_ms'])} (lockstep: as fast as the loop)")
        steps = case1.steps
        print("CPU per step while time ran: " + ", ".join(
            f"{name} {1e3 * cpu / steps:.2f} ms" for name, cpu in sorted(res.cpu_s.items()))
            + f"; total {1e3 * sum(res.cpu_s.values()) / steps:.1f} ms on {os.cpu_count()} cores")

        scale = scale_scenario(case1, 9)
        scale = replace(scale, duration_s=40.0 if args.quick else 100.0)
        res, timing = run_distributed(scale, tmp / "scale")
        t = res.timings
        print(f"\n== Scale lockstep: 1 leader + 9 followers, {len(res.rss_kib)} processes, "
              f"{scale.duration_s:.0f} s simulated")
        print(f"start-up: {t['startup_s']:.2f} s; stepping {t['stepping_s']:.2f} s -> real-time factor "
              f"{t['realtime_factor']:.1f} (aim >= 5)")
        print(f"odometry -> all thrusts per step: {fmt_ms(timing['odom_to_all_thrusts_ms'])}")
        rss = res.rss_kib
        for name in sorted(rss):
            print(f"  VmRSS {name:<16} {rss[name] / 1024:7.1f} MiB")
        print(f"  VmRSS total {sum(rss.values()) / 1024:.0f} MiB, median per process "
              f"{sorted(rss.values())[len(rss) // 2] / 1024:.1f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
