"""End-to-end latency and rates of the ROS bridges: ROS 1 (a real roscore) beside ROS 2 (DDS).

For each transport that is installed, starts the three nodes as processes (operator at
200 Hz, UAV at 200 Hz, generator: control at 1/dt = 20 Hz, force stream at the device's
servo rate, 1 kHz), records ``--seconds`` in this process, and reports

- the force stream: messages received per second and the intervals between arrivals
  (p50/p99), against the 1 kHz the Touch driver's servo loop runs at;
- tick → delivery: from the servo tick that published a force (its stamp) to its arrival;
- pose → force: the age of the stylus pose a control step used (measured in the
  generator) plus the delivery of the force of that tick (a control step and its first
  force tick are the same tick);
- the achieved control rate.

ROS 1 runs against roscore on a free port; ROS 2 on its own ROS_DOMAIN_ID, localhost only
(Cyclone DDS), the recorder being the bridge's own ROS 2 transport (reliable, every
sample). Both run in the same call, one after the other, on the same
machine. Writes ``benchmarks/results/ros.json`` and ``.md``.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from reporting import arguments, write

# The repository's root, for the test suite's plain helpers (``tests/ros1_master.py``).
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def nodes(command: str, env: dict[str, str]) -> list[subprocess.Popen[bytes]]:
    """Start the three nodes of ``safeteleop COMMAND`` (``ros`` or ``ros2``)."""
    return [
        subprocess.Popen(
            [sys.executable, "-m", "safeteleop", command, kind],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        for kind in ("uav", "operator", "generator")
    ]


def stop(processes: list[subprocess.Popen[bytes]]) -> None:
    for process in processes:
        os.killpg(process.pid, signal.SIGINT)
    for process in processes:
        process.wait(timeout=30)


def record_ros1(seconds: float) -> tuple[list[tuple[float, float]], list[tuple[float, Any]]]:
    """Return ``(arrival, stamp)`` of each force and ``(arrival, values)`` of each state."""
    from tests.ros1_master import free_port, master_env, start_roscore

    from safeteleop.apps.ros.ros1 import bridge as ros_bridge

    port = free_port()
    env = master_env(port, Path("/tmp") / f"ros_bench_{port}")
    os.environ.update({k: env[k] for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOSTNAME")})
    core = start_roscore(port, env)
    started: list[subprocess.Popen[bytes]] = []
    forces: list[tuple[float, float]] = []
    states: list[tuple[float, Any]] = []
    try:
        time.sleep(3.0)
        rospy = ros_bridge.import_rospy()
        from geometry_msgs.msg import WrenchStamped
        from std_msgs.msg import Float64MultiArray

        rospy.init_node("safeteleop_ros_bench", anonymous=True, disable_signals=True)
        rospy.Subscriber(
            "/phantom/force_feedback",
            WrenchStamped,
            lambda m: forces.append((time.time(), m.header.stamp.to_sec())),
            tcp_nodelay=True,
        )
        rospy.Subscriber(
            "/safeteleop/state",
            Float64MultiArray,
            lambda m: states.append((time.time(), np.array(m.data))),
        )
        started = nodes("ros", env)
        time.sleep(seconds)
    finally:
        stop([*started, core])
    return forces, states


def record_ros2(seconds: float) -> tuple[list[tuple[float, float]], list[tuple[float, Any]]]:
    """The same over DDS (ROS 2 names and QoS)."""
    from safeteleop.apps.ros.ros2.bridge import Ros2Transport

    number = random.SystemRandom().randrange(1, 200)
    env = dict(os.environ, ROS_DOMAIN_ID=str(number), ROS_LOCALHOST_ONLY="1")
    env.pop("CYCLONEDDS_URI", None)
    forces: list[tuple[float, float]] = []
    states: list[tuple[float, Any]] = []
    # The recorder is the bridge's own transport: every sample to its callback.
    recorder = Ros2Transport("safeteleop_ros_bench", environ=env)
    recorder.subscribe(
        "/phantom/force_feedback",
        "geometry_msgs/WrenchStamped",
        lambda m: forces.append((time.time(), m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)),
        "events",
    )
    recorder.subscribe(
        "/safeteleop/state",
        "std_msgs/Float64MultiArray",
        lambda m: states.append((time.time(), np.array(m.data))),
        "events",
    )
    started = nodes("ros2", env)
    try:
        time.sleep(seconds)
    finally:
        stop(started)
        recorder.close()
    return forces, states


def measures(
    forces: list[tuple[float, float]],
    states: list[tuple[float, Any]],
) -> dict[str, Any]:
    """The rates and latencies of one transport (the first 1 s of forces left out)."""
    arrivals = np.array([a for a, _ in forces[1000:]])
    stamps = np.array([s for _, s in forces[1000:]])
    delivery = (arrivals - stamps) * 1e3
    intervals = np.diff(arrivals) * 1e3
    state_arrivals = np.array([a for a, _ in states[20:]])
    pose_age = np.array([s[-3] for _, s in states[20:]]) * 1e3
    nearest = np.clip(np.searchsorted(arrivals, state_arrivals), 0, len(arrivals) - 1)
    pose_to_force = pose_age + delivery[nearest]

    def percentiles(values: np.ndarray) -> dict[str, float]:
        return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99))}

    return {
        "force_rate_hz": float((len(arrivals) - 1) / (arrivals[-1] - arrivals[0])),
        "force_interval_ms": percentiles(intervals),
        "tick_to_delivery_ms": percentiles(delivery),
        "pose_to_force_ms": percentiles(pose_to_force),
        "control_rate_hz": float(
            (len(state_arrivals) - 1) / (state_arrivals[-1] - state_arrivals[0])
        ),
        "force_samples": len(arrivals),
        "control_steps": len(state_arrivals),
    }


def main() -> None:
    parser = arguments(__doc__)
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    results: dict[str, Any] = {}
    if shutil.which("roscore"):
        results["ros1"] = measures(*record_ros1(args.seconds))
    else:
        print("ros_bench: ROS 1 skipped (roscore is not installed)")
    try:
        import cyclonedds.domain  # noqa: F401
    except ImportError:
        print("ros_bench: ROS 2 skipped (pip install 'safeteleop[ros2]')")
    else:
        results["ros2"] = measures(*record_ros2(args.seconds))
    if not results:
        raise SystemExit("ros_bench: neither ROS 1 nor ROS 2 is installed")
    labels = {"ros1": "ROS 1 (rospy, TCPROS)", "ros2": "ROS 2 (Cyclone DDS)"}
    header = "| measure | " + " | ".join(f"{labels[k]} p50 | p99" for k in results) + " |\n"
    header += "|---|" + "---:|---:|" * len(results) + "\n"
    rows = (
        ("force interval (ms)", "force_interval_ms"),
        ("tick → delivery (ms)", "tick_to_delivery_ms"),
        ("pose → force (ms)", "pose_to_force_ms"),
    )
    table = header + "".join(
        f"| {label} | "
        + " | ".join(
            f"{results[k][key]['p50']:.2f} | {results[k][key]['p99']:.2f}" for k in results
        )
        + " |\n"
        for label, key in rows
    )
    table += "\n" + "".join(
        f"{labels[k]}: force stream {r['force_rate_hz']:.1f} Hz received (target 1000 Hz), "
        f"{r['force_samples']} forces; control {r['control_rate_hz']:.2f} Hz (target 20 Hz), "
        f"{r['control_steps']} steps.\n"
        for k, r in results.items()
    )
    write(args.out, "ros", results, table)


if __name__ == "__main__":
    main()
