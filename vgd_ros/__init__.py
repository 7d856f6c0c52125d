"""vgd_ros: Volume Geometric Decomposition of multi-view captures, as a ROS 2 node graph."""

__version__ = "0.1.0"
