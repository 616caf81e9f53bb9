# omni_msgs/OmniFeedback, as the omni_common Touch driver subscribes it on
# /phantom/force_feedback: the force to render (N) and the end effector position.
geometry_msgs/Vector3  force
geometry_msgs/Vector3  position
