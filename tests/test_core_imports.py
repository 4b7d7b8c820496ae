"""The ROS-free core imports with rclpy unavailable (style.md, issue 2)."""

import subprocess
import sys

CORE_MODULES = [
    "usv_plant_sim.vessel_model", "usv_plant_sim.plant", "usv_plant_sim.disturbance", "usv_plant_sim.plant_config",
    "usv_formation_msgs_py.frames", "usv_formation_msgs_py.topics", "usv_formation_msgs_py.validation",
    "usv_formation_control.reference", "usv_formation_control.condensed_mpc", "usv_formation_control.qp",
    "usv_formation_control.dual_mpc", "usv_formation_control.leader", "usv_formation_control.follower",
    "usv_formation_control.tracking_differentiator", "usv_formation_control.disturbance_observer",
    "usv_formation_control.adaptive_weights", "usv_formation_control.collision_avoidance",
    "usv_formation_control.scenario", "usv_formation_control.simulator", "usv_formation_control.metrics",
    "usv_formation_control.timeseries", "usv_formation_control.step_record", "usv_formation_control.figures",
    "usv_formation_control.compare", "usv_formation_control.report", "usv_formation_control.cli",
    "usv_formation_control.bag.reader", "usv_plant_sim.watchdog", "usv_formation_control.degraded_modes",
    "usv_plant_sim.sample_filter", "usv_formation_control.mpc_fallback",
]


def test_core_imports_without_rclpy():
    code = (
        "import sys\n"
        "for name in ('rclpy', 'rclpy.node', 'nav_msgs', 'geometry_msgs', 'diagnostic_msgs', 'rosgraph_msgs',"
        " 'trajectory_msgs'):\n"
        "    sys.modules[name] = None\n"
        f"import importlib\nfor m in {CORE_MODULES!r}:\n    importlib.import_module(m)\n"
        "assert 'rclpy' not in [k for k, v in sys.modules.items() if v is not None]\n"
        "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
