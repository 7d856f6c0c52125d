"""The ROS 2 nodes of vgd_ros: thin drivers of the core stages (parameters, QoS, conversion)."""
