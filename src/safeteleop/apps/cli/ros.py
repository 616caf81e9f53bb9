"""``safeteleop ros`` and ``ros2``: one bridge node (generator, uav, operator), or all three."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

from safeteleop.apps.cli.arguments import bounded, law_flags, law_values, refuse

if TYPE_CHECKING:
    from safeteleop.config.laws import Condition
    from safeteleop.config.scenario import Scenario


def add(commands: Any, law: argparse.ArgumentParser) -> None:
    """Add ``ros`` and ``ros2`` to the subcommands (the same nodes, presets and flags)."""
    for name in ("ros", "ros2"):
        _bridge_arguments(commands.add_parser(name, parents=[law]), ros2=name == "ros2")


def _bridge_arguments(parser: argparse.ArgumentParser, ros2: bool) -> None:
    """Add the arguments of ``ros`` and ``ros2`` (the same nodes, presets and flags).

    The UAV stacks that have no ROS 1 interface (PX4's DDS bridge, AP_DDS, crazyswarm2)
    are offered by ``ros2`` only.
    """
    from safeteleop.apps.ros.devices import DEVICES
    from safeteleop.apps.ros.uavs import UAVS

    parser.add_argument("node", choices=("generator", "uav", "operator", "launch"))
    parser.add_argument("--scenario", default="paper_wall", help="scenario name or TOML file")
    parser.add_argument(
        "--device",
        choices=tuple(DEVICES),
        default="generic",
        help="haptic device driver: its topics, force type, units and axes "
        "(default: generic PoseStamped/WrenchStamped)",
    )
    parser.add_argument(
        "--uav",
        choices=tuple(name for name, uav in UAVS.items() if ros2 or uav.ros1),
        default="generic",
        help="UAV stack: its setpoint topic, type, frame and rate, and its "
        "state topics (default: generic Twist/Odometry; mavros: PX4 "
        "through MAVROS; hector: hector_quadrotor"
        + (
            "; px4: PX4's own uXRCE-DDS bridge; ardupilot: AP_DDS; crazyflie: crazyswarm2"
            if ros2
            else ""
        )
        + ")",
    )
    parser.add_argument(
        "--axis-map",
        default=None,
        help="device axis of each world axis, e.g. +x,-z,+y (default: the device preset's)",
    )
    parser.add_argument(
        "--rate",
        type=bounded(0.0, strict=True, maximum=10_000.0),
        default=200.0,
        help="loop rate of the uav and operator nodes, Hz (default: 200)",
    )


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Run ``safeteleop ros`` or ``safeteleop ros2`` from its parsed arguments."""
    return run_ros2(args) if args.command == "ros2" else run_ros(args)


def run_ros(args: argparse.Namespace) -> int:
    """Run ``safeteleop ros NODE``: one ROS 1 node, or ``launch`` for all three."""
    from safeteleop.apps.ros.ros1 import bridge as ros_bridge

    try:
        ros_bridge.import_rospy()
    except ImportError:
        print(
            "error: ROS 1 is not installed (apt-get install ros-core python3-rospy "
            "python3-geometry-msgs python3-nav-msgs python3-tf2-ros)",
            file=sys.stderr,
        )
        return 2
    if args.node == "launch":
        return ros_bridge.launch(args.scenario, law_flags(args), args.device, args.uav)
    try:
        scenario, condition, options = _bridge_node(args)
    except ValueError as error:
        return refuse(error)
    ros_bridge.run_node(
        args.node, scenario, condition if args.node == "generator" else None, **options
    )
    return 0


def run_ros2(args: argparse.Namespace) -> int:
    """Run ``safeteleop ros2 NODE``: one ROS 2 node over DDS, or ``launch`` for all three."""
    try:
        import cyclonedds.domain  # noqa: F401 - the [ros2] extra

        from safeteleop.apps.ros.ros2 import bridge as ros2_bridge
    except ImportError:
        print(
            "error: ROS 2 needs Cyclone DDS's Python bindings: pip install 'safeteleop[ros2]'",
            file=sys.stderr,
        )
        return 2
    ros_args = getattr(args, "ros_args", [])
    try:
        ros2_bridge.parse_ros_args(ros_args)
        ros2_bridge.domain_id()
    except ValueError as error:
        return refuse(error)
    if args.node == "launch":
        return ros2_bridge.launch(args.scenario, law_flags(args), args.device, args.uav, ros_args)
    try:
        scenario, condition, options = _bridge_node(args)
    except ValueError as error:
        return refuse(error)
    return ros2_bridge.run_node(
        args.node,
        scenario,
        condition if args.node == "generator" else None,
        ros_args=ros_args,
        **options,
    )


def _bridge_node(args: argparse.Namespace) -> tuple[Scenario, Condition, dict[str, object]]:
    """Return the scenario, the checked force law and the node options of ``ros``/``ros2``.

    Raises
    ------
    ValueError
        For an axis map or a law that cannot be made (before any middleware starts).
    """
    from safeteleop.apps.ros.devices import DEVICES
    from safeteleop.apps.ros.output_stage import AxisMap
    from safeteleop.apps.ros.uavs import UAVS
    from safeteleop.config.laws import condition_for
    from safeteleop.config.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    device = DEVICES[args.device]
    axis_map = AxisMap(tuple((args.axis_map or ",".join(device.axis_map)).split(",")))
    condition = condition_for(args.method, **law_values(args))
    condition.law.create(scenario.barriers, scenario.dt, scenario.K)  # checked first
    options: dict[str, object] = {"axis_map": axis_map, "device": device, "uav": UAVS[args.uav]}
    if args.node == "operator":
        options["rate_hz"] = args.rate
    if args.node == "uav":
        options = {"rate_hz": args.rate, "uav": UAVS[args.uav]}
    return scenario, condition, options
