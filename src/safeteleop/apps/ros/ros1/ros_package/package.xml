<?xml version="1.0"?>
<package format="2">
  <name>safeteleop</name>
  <version>0.1.0</version>
  <description>Safe and stable haptic teleoperation of UAVs: the haptic generator, a UAV and a
    simulated operator as ROS 1 nodes (the Python package safeteleop).</description>
  <maintainer email="dev@safeteleop.invalid">safeteleop developers</maintainer>
  <license>MIT</license>
  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>tf2_ros</exec_depend>
</package>
