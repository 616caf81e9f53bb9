"""Tests of what a person runs: the CLI, the live page, replay, the ROS 1 and ROS 2 bridges."""
