"""A ROS 1 node of its own that sends the generator bad UAV states and records its answers.

``python -m tests.ros1_bad_state OUT.json``: with the stylus at rest, it publishes calm
Odometry on ``/uav/odom`` until the generator's state flows, then each of
:data:`tests.ros_state.BAD_STATES` for 2 s, and writes what came back on
``/uav/cmd_vel`` (time, speed) and ``/safeteleop/state`` (the fault bits), and when each bad
state began, all on this process's clock. A process of its own: rospy's publishers and
subscribers of one test process proved order-dependent across a module's tests.
"""

import json
import sys
import time

import numpy as np

from safeteleop.apps.ros.ros1 import bridge as ros_bridge
from tests.ros_state import CALM_STATE, send_bad_states


def main(out):
    """Send the states, record the answers into ``out``."""
    rospy = ros_bridge.import_rospy()
    from geometry_msgs.msg import PoseStamped, Twist
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64MultiArray

    rospy.init_node("safeteleop_bad_state", anonymous=True, disable_signals=True)
    states, commands = [], []
    rospy.Subscriber(
        "/safeteleop/state", Float64MultiArray, lambda m: states.append(int(m.data[-1]))
    )
    rospy.Subscriber(
        "/uav/cmd_vel",
        Twist,
        lambda m: commands.append((time.monotonic(), float(np.hypot(m.linear.x, m.linear.y)))),
    )
    odometry = rospy.Publisher("/uav/odom", Odometry, queue_size=10)
    stylus = rospy.Publisher("/phantom/pose", PoseStamped, queue_size=10)

    def send(p, v):
        message = Odometry()
        message.header.stamp = rospy.Time.now()
        message.header.frame_id = message.child_frame_id = "world"
        message.pose.pose.orientation.w = 1.0
        message.pose.pose.position.x, message.pose.pose.position.y = p
        message.twist.twist.linear.x, message.twist.twist.linear.y = v
        odometry.publish(message)
        pose = PoseStamped()
        pose.header.stamp = message.header.stamp
        pose.pose.orientation.w = 1.0
        stylus.publish(pose)

    deadline = time.monotonic() + 60
    while len(states) <= 10 and time.monotonic() < deadline:
        send(*CALM_STATE)
        time.sleep(0.01)
    calm = len(states)
    marks = send_bad_states(send)
    time.sleep(0.2)
    with open(out, "w") as file:
        json.dump({"calm": calm, "marks": marks, "commands": commands, "faults": states}, file)
    rospy.signal_shutdown("done")


if __name__ == "__main__":
    main(sys.argv[1])
