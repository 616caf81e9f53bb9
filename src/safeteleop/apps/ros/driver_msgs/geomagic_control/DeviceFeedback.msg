# geomagic_control/DeviceFeedback, as the WPI-AIM ros_geomagic driver subscribes it:
# the force to render (N), the position to hold, and per-axis locks.
geometry_msgs/Vector3  force
geometry_msgs/Vector3  position
bool[] lock
