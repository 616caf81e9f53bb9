"""End-to-end latency and rates of the ROS bridge against a real roscore (needs ROS 1).

Starts roscore on a free port and the three nodes (operator at 200 Hz, UAV at 200 Hz,
generator: control at 1/dt = 20 Hz, force stream at the device's servo rate, 1 kHz),
records 20 s, and reports

- the force stream: messages received per second and the intervals between arrivals
  (p50/p99), against the 1 kHz the Touch driver's servo loop runs at;
- tick → delivery: from the servo tick that published a force (its stamp) to its arrival;
- pose → force: the age of the stylus pose a control step used (measured in the
  generator) plus the delivery of the force of that tick (a control step and its first
  force tick are the same tick);
- the achieved control rate.

Writes ``benchmarks/results/ros.json`` and ``.md``.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from reporting import arguments, write
from safeteleop.apps import ros_bridge


def main() -> None:
    parser = arguments(__doc__)
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1",
               ROS_HOSTNAME="127.0.0.1", ROS_HOME=str(Path("/tmp") / f"ros_bench_{port}"))
    os.environ.update({k: env[k] for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOSTNAME")})
    core = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    nodes = []
    try:
        time.sleep(3.0)
        rospy = ros_bridge.import_rospy()
        from geometry_msgs.msg import WrenchStamped
        from std_msgs.msg import Float64MultiArray

        rospy.init_node("safeteleop_ros_bench", anonymous=True, disable_signals=True)
        forces, states = [], []
        rospy.Subscriber("/phantom/force_feedback", WrenchStamped,
                         lambda m: forces.append((rospy.get_time(), m.header.stamp.to_sec())),
                         tcp_nodelay=True)
        rospy.Subscriber("/safeteleop/state", Float64MultiArray,
                         lambda m: states.append((rospy.get_time(), np.array(m.data))))
        for kind in ("uav", "operator", "generator"):
            nodes.append(subprocess.Popen([sys.executable, "-m", "safeteleop", "ros", kind],
                                          env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL, start_new_session=True))
        time.sleep(args.seconds)
    finally:
        for process in [*nodes, core]:
            os.killpg(process.pid, signal.SIGINT)
        for process in [*nodes, core]:
            process.wait(timeout=30)
    arrivals = np.array([a for a, _ in forces[1000:]])
    stamps = np.array([s for _, s in forces[1000:]])
    delivery = (arrivals - stamps) * 1e3
    intervals = np.diff(arrivals) * 1e3
    force_rate = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
    state_arrivals = np.array([a for a, _ in states[20:]])
    pose_age = np.array([s[-3] for _, s in states[20:]]) * 1e3
    nearest = np.clip(np.searchsorted(arrivals, state_arrivals), 0, len(arrivals) - 1)
    pose_to_force = pose_age + delivery[nearest]
    steps = np.array([s[0] for _, s in states[20:]])
    control_rate = (len(steps) - 1) / (state_arrivals[-1] - state_arrivals[0])

    def percentiles(values: np.ndarray) -> dict[str, float]:
        return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99))}

    results = {
        "force_rate_hz": float(force_rate),
        "force_interval_ms": percentiles(intervals),
        "tick_to_delivery_ms": percentiles(delivery),
        "pose_to_force_ms": percentiles(pose_to_force),
        "control_rate_hz": float(control_rate), "force_samples": len(arrivals),
        "control_steps": len(steps),
    }
    rows = (("force interval (ms)", "force_interval_ms"),
            ("tick → delivery (ms)", "tick_to_delivery_ms"),
            ("pose → force (ms)", "pose_to_force_ms"))
    table = "| measure | p50 | p99 |\n|---|---:|---:|\n" + "".join(
        f"| {label} | {results[key]['p50']:.2f} | {results[key]['p99']:.2f} |\n"
        for label, key in rows)
    table += (f"\nForce stream: {force_rate:.1f} Hz received (target 1000 Hz), "
              f"{len(arrivals)} forces; control: {control_rate:.2f} Hz (target 20 Hz), "
              f"{len(steps)} steps.\n")
    write(args.out, "ros", results, table)


if __name__ == "__main__":
    main()
