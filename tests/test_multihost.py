"""Fault-injection test 4 of issue 5: one "host" per vessel, Fast DDS over UDP, then a degraded link.

Each vessel's plant and controller run in their own network namespace, the recorder and
the operator (``tests/netns_operator.py``: the orchestrator's ``GraphWatcher``, which
waits for the graph and starts the plants) in a fourth; the namespaces are joined by veth
pairs to a bridge on a private 10.77.n.0/24 (``tests/netns_harness.py``). Fast DDS uses its
UDPv4 transport only (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``; shared memory would work
across namespaces of one machine and hide the network) and discovers by multicast over
the bridge (``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``). The nodes' command lines are those
``usv-formation run --plan-only`` prints (``orchestrator.node_commands``).

- Lockstep Case I (40 s simulated) matches the in-process ``usv-formation sim`` in every
  column within 1e-9 (wall-clock ``solve_ms`` aside), read back with ``usv-formation
  replay``; the vessels' traffic really crossed their links (byte counters of the bridge ports).
- Realtime Case I with usv1's link degraded (100 ms one-way delay and 20 % loss, both
  directions): netem when the kernel has it, else ``tests/link_relay.py`` (an Ethernet
  relay below DDS). Asserted from the bag (``rosbags``) and the logs: nothing crashes,
  no non-finite or out-of-limit thrust, the degradation is visible on status (usv1's
  plant ``CMD_LOST``; the follower's ``degraded`` state once the lead's follower wiring
  reports it), and the formation error stays bounded (see ``ERROR_BOUND_M``).

Needs root (``ip netns``); skipped with the reason otherwise.
"""

from __future__ import annotations

import json
import math
import random
import subprocess
import time
from pathlib import Path

import netns_harness as nh
import pytest

from usv_formation_control import cli
from usv_formation_control.scenario import load_scenario

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
CASE1 = ROOT / "scenarios" / "case1_sinusoid.yaml"
VESSELS = ("usv0", "usv1", "usv2")
DEGRADED = "usv1"
DELAY_MS, LOSS = 100.0, 0.2
REALTIME_S = 60.0

ERROR_BOUND_M = 6.0
"""Bound on every follower's formation error in the degraded realtime run [m]. Case I starts
the followers 4.2 m (usv1) and 5.0 m (usv2) from their formation points; the in-process
simulation only shrinks that. A follower whose inputs stall is first held by its own
plant's zero-order hold, then (CMD_LOST after 0.5 s) its thrust ramps to zero over 1 s and it
coasts: at the formation's ~1-1.6 m/s a stall of the order of one second opens a gap of
about a metre. So: the initial error plus 1 m."""
STEADY_BOUND_M = 1.5
"""Bound on the formation error after ``STEADY_AFTER_S`` in the degraded run [m]: the
undisturbed realtime run holds it below 0.5 m after 40 s (tests/test_run.py); the delayed,
lossy reference and neighbour odometry may cost about a metre (see ERROR_BOUND_M)."""
STEADY_AFTER_S = 40.0


@pytest.fixture
def testnet(tmp_path):
    reason = nh.netns_unavailable_reason()
    if reason:
        pytest.skip(reason)
    net = nh.TestNet(tmp_path)
    yield net
    net.close()
    assert not net.leftovers(), net.leftovers()


def placement() -> dict[str, str]:
    out = {"recorder": "base", "operator": "base"}
    for v in VESSELS:
        ctrl = "leader" if v == "usv0" else "follower"
        out[f"{v}_plant"] = out[f"{v}_{ctrl}"] = v
    return out


def run_formation(net: nh.TestNet, out: Path, overrides: list[str], realtime: bool,
                  links: dict[str, nh.LinkQuality] | None = None, timeout_s: float = 300.0):
    links = links or {}
    net.add_host("base")
    for v in VESSELS:
        net.add_host(v, links.get(v))
    sc = load_scenario(CASE1, overrides)
    domain = random.randint(100, 200)
    f = nh.Formation(net, sc, out, realtime, placement(), nh.child_env(domain, network=True))
    t0 = time.monotonic()
    f.start_nodes()
    f.start_operator(domain, timeout_s=120.0)
    lines = f.wait_done(timeout_s)
    t_done = time.monotonic()
    codes = f.stop()
    return sc, f, lines, codes, {"run_s": t_done - t0, "total_s": time.monotonic() - t0}


def test_lockstep_case1_across_namespaces_equals_sim(testnet, tmp_path):
    sc, f, lines, codes, times = run_formation(testnet, tmp_path / "run", ["duration_s=40"], realtime=False)
    assert all(c == 0 for c in codes.values()), (codes, lines)
    # Every vessel's traffic crossed its veth: at least its 200 odometry samples (~0.7 kB each).
    for v in VESSELS:
        assert testnet.link_bytes(v) > sc.steps * 700, (v, testnet.link_bytes(v))
    assert testnet.link_bytes("base") > 3 * sc.steps * 700
    assert cli.main(["replay", str(tmp_path / "run" / "bag"), "--out", str(tmp_path / "replay")]) == 0
    assert cli.main(["sim", str(CASE1), "--out", str(tmp_path / "sim"), "--set", "duration_s=40"]) == 0
    diffs = nh.compare_with_sim(tmp_path / "replay" / "timeseries.csv", tmp_path / "sim" / "timeseries.csv")
    assert diffs == [], diffs
    print(f"lockstep across namespaces: {times}, {lines[-1]}, bytes " +
          ", ".join(f"{h} {testnet.link_bytes(h)}" for h in ("base", *VESSELS)))


@pytest.mark.slow
def test_realtime_with_a_delayed_lossy_link_degrades_gracefully(testnet, tmp_path):
    use_netem, why = nh.netem_available()
    link = nh.LinkQuality(DELAY_MS, LOSS)
    sc, f, lines, codes, times = run_formation(testnet, tmp_path / "run", [f"duration_s={REALTIME_S:g}"],
                                               realtime=True, links={DEGRADED: link}, timeout_s=REALTIME_S + 240)
    shaper = testnet.hosts[DEGRADED].shaper
    assert shaper == ("netem" if use_netem else "relay"), (shaper, why)
    # Nothing crashed: every node ran to the end and stopped on SIGINT with exit 0.
    assert all(c == 0 for c in codes.values()), (codes, lines)
    for name in codes:
        text = f.log(name).read_text(errors="replace")
        assert "Traceback" not in text, (name, text[-2000:])
    if shaper == "relay":
        stats = json.loads(testnet.relay_stats[DEGRADED].read_text())
        for name, d in stats["directions"].items():
            assert d["read"] > 500 and d["errors"] == 0, (name, d)
            assert abs(d["dropped"] / d["read"] - LOSS) < 0.05, (name, d)  # the loss really happened
    view = nh.read_bag(tmp_path / "run" / "bag")
    assert nh.bad_thrusts(view, sc.limits) == []
    # Every vessel's odometry reached the recorder (reliable QoS repairs the losses).
    for v in VESSELS:
        assert len(view.odom[v]) >= 0.95 * sc.steps, (v, len(view.odom[v]))
    # Degraded states on status.
    plant_states = [vals.get("watchdog_state") for _, vals in view.status[f"{DEGRADED}/plant"]]
    follower = [vals for _, vals in view.status[f"{DEGRADED}/controller"]]
    lost_episodes = sum(1 for a, b in zip(plant_states, plant_states[1:]) if b == "CMD_LOST" and a != "CMD_LOST")
    degraded = sorted({vals["degraded"] for vals in follower if "degraded" in vals})
    errors = nh.formation_errors(view, sc)
    summary = {v: {"max_m": max(e for _, e in rows),
                   "max_after_m": max(e for t, e in rows if t >= STEADY_AFTER_S),
                   "rms_after_m": math.sqrt(sum(e * e for t, e in rows if t >= STEADY_AFTER_S)
                                            / sum(1 for t, _ in rows if t >= STEADY_AFTER_S))}
               for v, rows in errors.items()}
    skipped = max(int(vals.get("skipped_steps", 0)) for vals in follower)
    print(f"degraded link ({shaper}, {DELAY_MS:g} ms, {LOSS:.0%}): {times}; plant CMD_LOST episodes {lost_episodes}, "
          f"follower degraded states {degraded}, skipped steps {skipped}; formation error {summary}")
    (tmp_path / "summary.json").write_text(json.dumps({"times": times, "cmd_lost": lost_episodes,
                                                        "degraded": degraded, "errors": summary}, indent=1))
    for v, s in summary.items():
        assert s["max_m"] <= ERROR_BOUND_M, (v, s)
        assert s["max_after_m"] <= STEADY_BOUND_M, (v, s)
    # The undegraded follower kept its plant fed.
    assert "CMD_LOST" not in {vals.get("watchdog_state") for _, vals in view.status["usv2/plant"]}
    assert lost_episodes >= 1 or "LEADER_LOST" in degraded, (
        "the degraded link should show on status (plant CMD_LOST or follower LEADER_LOST)")


@pytest.mark.xfail(strict=True, reason="orchestrator.plan_run does not pass the run's mode to leader_config / "
                   "follower_config, so `run --realtime` controllers run their lockstep logic; when this passes, "
                   "remove the workaround in netns_harness.Formation and this marker")
def test_realtime_plan_gives_the_controllers_the_realtime_mode(tmp_path):
    from usv_formation_control import orchestrator as orch

    plan = orch.plan_run(load_scenario(CASE1, []), tmp_path, realtime=True)
    for n in plan.nodes:
        if n.role in ("controller", "plant"):
            assert "mode: realtime" in n.params_yaml, n.name
