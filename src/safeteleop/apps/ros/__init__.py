"""The ROS bridge: the generator, UAV and operator nodes over ROS 1 and ROS 2.

One node core (:mod:`.nodes`) over a :class:`~.transport.Transport`; the device and UAV
presets as data (:mod:`.devices`, :mod:`.uavs`); the transports and their launchers in
:mod:`.ros1` (rospy) and :mod:`.ros2` (DDS).
"""
