"""The message definitions of the stacks safeteleop flies on ROS 2, as their packages ship them.

Transcribed from the stacks' published field lists (px4_msgs at MESSAGE_VERSION 0,
crazyswarm2's crazyflie_interfaces), for rosbags to parse: the tests' own account of the
types, independent of safeteleop's ``ros2/messages.py``.
"""

#: ``.msg`` text by ROS 2 type name.
DEFINITIONS = {
    "px4_msgs/msg/TrajectorySetpoint": """
uint64 timestamp
float32[3] position
float32[3] velocity
float32[3] acceleration
float32[3] jerk
float32 yaw
float32 yawspeed
""",
    "px4_msgs/msg/OffboardControlMode": """
uint64 timestamp
bool position
bool velocity
bool acceleration
bool attitude
bool body_rate
bool thrust_and_torque
bool direct_actuator
""",
    "px4_msgs/msg/VehicleOdometry": """
uint64 timestamp
uint64 timestamp_sample
uint8 pose_frame
float32[3] position
float32[4] q
uint8 velocity_frame
float32[3] velocity
float32[3] angular_velocity
float32[3] position_variance
float32[3] orientation_variance
float32[3] velocity_variance
uint8 reset_counter
int8 quality
""",
    "crazyflie_interfaces/msg/VelocityWorld": """
std_msgs/Header header
geometry_msgs/Vector3 vel
float32 yaw_rate
""",
}
