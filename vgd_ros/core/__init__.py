"""The ROS-free algorithms of vgd_ros: numpy/scipy/OpenCV in, frozen dataclasses out.

Nothing under this package imports rclpy; the nodes, the offline runner, the tests and the
benchmarks all call these modules.
"""
