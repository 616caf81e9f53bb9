"""ROS 2 glue: the DDS (Cyclone) transport, ROS 2 names, QoS and arguments, message types."""
