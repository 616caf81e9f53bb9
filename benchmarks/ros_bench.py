"""End-to-end latency and rate of the ROS bridge against a real roscore (needs ROS 1).

Starts roscore on a free port and the three nodes (operator at 200 Hz, UAV at 200 Hz,
generator at 1/dt = 20 Hz), records 20 s, and reports

- pose → force: from the arrival of the stylus pose the generator used to the arrival
  of the force message it published (the pose's age at the step, measured in the
  generator, plus the force message's delivery to a subscriber);
- step → delivery: from the generator's step (the force's stamp) to its arrival;
- the achieved generator rate.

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
    arrivals = np.array([a for a, _ in forces[20:]])
    stamps = np.array([s for _, s in forces[20:]])
    delivery = (arrivals - stamps) * 1e3
    pose_age = np.array([s[-3] for _, s in states[20:]]) * 1e3
    count = min(len(delivery), len(pose_age))
    pose_to_force = pose_age[:count] + delivery[:count]
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    results = {
        "pose_to_force_ms": {"p50": float(np.percentile(pose_to_force, 50)),
                             "p99": float(np.percentile(pose_to_force, 99))},
        "step_to_delivery_ms": {"p50": float(np.percentile(delivery, 50)),
                                "p99": float(np.percentile(delivery, 99))},
        "generator_rate_hz": float(rate), "samples": int(count),
    }
    table = ("| measure | p50 | p99 |\n|---|---:|---:|\n"
             f"| pose → force (ms) | {results['pose_to_force_ms']['p50']:.2f} | "
             f"{results['pose_to_force_ms']['p99']:.2f} |\n"
             f"| step → delivery (ms) | {results['step_to_delivery_ms']['p50']:.2f} | "
             f"{results['step_to_delivery_ms']['p99']:.2f} |\n\n"
             f"Generator rate: {rate:.2f} Hz (target 20 Hz), {count} steps.\n")
    write(args.out, "ros", results, table)


if __name__ == "__main__":
    main()
