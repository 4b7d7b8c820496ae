"""Benchmark of the bag writer and reader on a run-sized bag.

The bag: STEPS control steps x 3 vessels x (odom, thrust, status, disturbance,
virtual_odom) plus one /formation/reference and one /clock message per step (306,000
messages for 18,000 steps), real CDR bytes from ``rclpy.serialization`` (a pool of
pre-serialised variants per topic, so serialisation stays out of the timed region).

Printed: write time and the median / p99 of one ``BagWriter.write`` call; file size;
read times (median of ROUNDS) of
  - raw mcap iteration (``mcap.reader.make_reader(...).iter_messages()``, the baseline),
  - our ``BagReader.records()`` (bytes, no decoding),
  - mcap + mcap_ros2 decoding (``iter_decoded_messages``, the decoding baseline),
  - our ``BagReader.messages()`` (decoded; default mcap_ros2 and ``decoder="rosbags"``),
  - our reader on the same file without its summary (the killed-recorder path),
with messages/s and the ratios against the baselines measured in the same run.

Run: ``.venv/bin/python bench/bench_bag.py [--steps 18000] [--rounds 3]``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from importlib.metadata import version
from pathlib import Path
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Transform, Twist, WrenchStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from usv_formation_control.bag.reader import open_bag
from usv_formation_control.bag.writer import BagWriter, qos_profile_dict, qos_profiles_yaml

VESSELS = ("usv0", "usv1", "usv2")
H_NS = 200_000_000  # control period 0.2 s
POOL = 64


def _odom(k: int, vid: str) -> Odometry:
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = k // 5, (k % 5) * H_NS
    m.header.frame_id = "world"
    m.child_frame_id = f"{vid}/base_link"
    m.pose.pose.position.x, m.pose.pose.position.y = 0.3 * k, math.sin(0.01 * k)
    m.pose.pose.orientation.z, m.pose.pose.orientation.w = math.sin(0.005 * k), math.cos(0.005 * k)
    m.twist.twist.linear.x, m.twist.twist.angular.z = 1.0, 0.01
    return m


def _wrench(k: int, vid: str) -> WrenchStamped:
    m = WrenchStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = k // 5, (k % 5) * H_NS
    m.header.frame_id = f"{vid}/base_link"
    m.wrench.force.x, m.wrench.torque.z = 10.0 + k, -0.5 * k
    return m


def _status(k: int, vid: str) -> DiagnosticArray:
    m = DiagnosticArray()
    m.header.stamp.sec, m.header.stamp.nanosec = k // 5, (k % 5) * H_NS
    st = DiagnosticStatus(level=DiagnosticStatus.OK, name=f"{vid}/controller", message="ok",
                          hardware_id=vid)
    st.values = [KeyValue(key=key, value=f"{0.1 * k:.4f}") for key in
                 ("mode", "solver_status", "iterations", "solve_ms", "watchdog", "dhat_u",
                  "dhat_v", "dhat_r")]
    m.status = [st]
    return m


def _reference(k: int) -> MultiDOFJointTrajectory:
    m = MultiDOFJointTrajectory()
    m.header.stamp.sec, m.header.stamp.nanosec = k // 5, (k % 5) * H_NS
    m.header.frame_id = "world"
    m.joint_names = ["formation_reference"]
    p = MultiDOFJointTrajectoryPoint()
    tr = Transform()
    tr.translation.x, tr.rotation.w = 0.3 * k, 1.0
    p.transforms, p.velocities, p.accelerations = [tr], [Twist()], [Twist()]
    m.points = [p]
    return m


def _clock(k: int) -> Clock:
    m = Clock()
    m.clock.sec, m.clock.nanosec = k // 5, (k % 5) * H_NS
    return m


def build_pools() -> tuple[dict[str, str], dict[str, list[bytes]]]:
    types: dict[str, str] = {}
    pools: dict[str, list[bytes]] = {}
    for vid in VESSELS:
        for name, type_name, make in (
                ("odom", "nav_msgs/msg/Odometry", _odom),
                ("thrust", "geometry_msgs/msg/WrenchStamped", _wrench),
                ("status", "diagnostic_msgs/msg/DiagnosticArray", _status),
                ("disturbance", "geometry_msgs/msg/WrenchStamped", _wrench),
                ("virtual_odom", "nav_msgs/msg/Odometry", _odom)):
            topic = f"/{vid}/{name}"
            types[topic] = type_name
            pools[topic] = [serialize_message(make(k, vid)) for k in range(POOL)]
    types["/formation/reference"] = "trajectory_msgs/msg/MultiDOFJointTrajectory"
    pools["/formation/reference"] = [serialize_message(_reference(k)) for k in range(POOL)]
    types["/clock"] = "rosgraph_msgs/msg/Clock"
    pools["/clock"] = [serialize_message(_clock(k)) for k in range(POOL)]
    return types, pools


def write_bag(bag_dir: Path, steps: int, types: dict[str, str],
              pools: dict[str, list[bytes]]) -> tuple[float, list[int], int]:
    qos = qos_profiles_yaml([qos_profile_dict(history="unknown", depth=0)])
    w = BagWriter(bag_dir)
    for topic, type_name in types.items():
        w.add_topic(topic, type_name, qos)
    order = list(types)
    lat: list[int] = []
    perf = time.perf_counter_ns
    t0 = time.perf_counter()
    for k in range(steps):
        base = k * H_NS
        for j, topic in enumerate(order):
            data = pools[topic][k % POOL]
            a = perf()
            w.write(topic, data, base + j * 1000, base)
            lat.append(perf() - a)
    w.close()
    return time.perf_counter() - t0, lat, w.message_count


def timed(fn: Callable[[], int], rounds: int) -> tuple[float, int]:
    times, n = [], 0
    for _ in range(rounds):
        t0 = time.perf_counter()
        n = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=18_000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()

    print(f"python {platform.python_version()}, cpus {os.cpu_count()}, mcap {version('mcap')}, "
          f"mcap-ros2-support {version('mcap-ros2-support')}, PyYAML {version('PyYAML')}")
    types, pools = build_pools()
    tmp = Path(tempfile.mkdtemp(prefix="bench_bag_"))
    try:
        bag_dir = tmp / "bag"
        wall, lat, n_msgs = write_bag(bag_dir, args.steps, types, pools)
        (mcap_path,) = bag_dir.glob("*.mcap")
        size = mcap_path.stat().st_size
        lat.sort()
        print(f"\nbag: {args.steps} steps, {len(types)} topics, {n_msgs} messages, "
              f"{size / 1e6:.1f} MB ({size / n_msgs:.0f} B/message)")
        print(f"write: {wall:.2f} s, {n_msgs / wall:,.0f} msg/s; one write() median "
              f"{lat[len(lat) // 2] / 1e3:.1f} us, p99 {lat[int(0.99 * len(lat))] / 1e3:.1f} us, "
              f"max {lat[-1] / 1e3:.0f} us")

        def mcap_raw() -> int:
            with open(mcap_path, "rb") as f:
                return sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())

        def mcap_decoded() -> int:
            with open(mcap_path, "rb") as f:
                r = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
                return sum(1 for _ in r.iter_decoded_messages())

        def ours_raw() -> int:
            return sum(1 for _ in open_bag(bag_dir).records())

        def ours_decoded() -> int:
            return sum(1 for _ in open_bag(bag_dir).messages())

        def ours_decoded_rosbags() -> int:
            return sum(1 for _ in open_bag(bag_dir, decoder="rosbags").messages())

        cut = tmp / "unfinished.mcap"
        with open(mcap_path, "rb") as f:
            summary = make_reader(f).get_summary()
        data_end = max(c.chunk_start_offset + c.chunk_length for c in summary.chunk_indexes)
        with open(mcap_path, "rb") as src, open(cut, "wb") as dst:
            dst.write(src.read(data_end + 16))  # cut inside the records after the last chunk

        def ours_unfinished() -> int:
            r = open_bag(cut)
            n = sum(1 for _ in r.records())
            if not r.truncated:
                raise RuntimeError("the cut file was not detected as unfinished")
            return n

        results = {}
        for name, fn in (("mcap raw iteration (baseline)", mcap_raw),
                         ("ours records() (raw)", ours_raw),
                         ("mcap + mcap_ros2 decoded (baseline)", mcap_decoded),
                         ("ours messages() (decoded)", ours_decoded),
                         ("ours messages(), decoder=rosbags", ours_decoded_rosbags),
                         ("ours records(), unfinished file (scan)", ours_unfinished)):
            t, n = timed(fn, args.rounds)
            results[name] = (t, n)
            print(f"read {name:42s} median {t:6.2f} s  {n / t:10,.0f} msg/s  ({n} messages)")
        base_raw = results["mcap raw iteration (baseline)"][0]
        base_dec = results["mcap + mcap_ros2 decoded (baseline)"][0]
        print(f"\nratio ours raw / mcap raw:            "
              f"{results['ours records() (raw)'][0] / base_raw:.2f}")
        print(f"ratio ours decoded / mcap raw:        "
              f"{results['ours messages() (decoded)'][0] / base_raw:.2f}")
        print(f"ratio ours decoded / mcap decoded:    "
              f"{results['ours messages() (decoded)'][0] / base_dec:.2f}")
        print(f"ratio ours rosbags decoder / mcap decoded: "
              f"{results['ours messages(), decoder=rosbags'][0] / base_dec:.2f}")
        print(f"ratio ours unfinished / ours finished: "
              f"{results['ours records(), unfinished file (scan)'][0] / results['ours records() (raw)'][0]:.2f}")
        if len({n for _, n in results.values()}) != 1:
            print("ERROR: readers disagree on the message count", file=sys.stderr)
            return 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
