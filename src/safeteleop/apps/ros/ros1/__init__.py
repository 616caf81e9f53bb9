"""ROS 1 glue: the rospy transport, the nodes' entry, roslaunch and the drivers' genpy types."""
