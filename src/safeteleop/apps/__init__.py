"""What a person runs: the command line, the live page, replay and the ROS 1 bridge."""
