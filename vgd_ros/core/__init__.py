"""The ROS-free algorithms of vgd_ros: numpy/scipy/OpenCV in, frozen dataclasses out.

One subpackage per stage of the node graph, in the order data flows: :mod:`.ingest` (images to
foreground sets), :mod:`.fusion` (sets to an occupancy grid), :mod:`.decomposition` (the grid to
ellipsoids and joints), :mod:`.model` (the Loose-Limbed model over time); beside them
:mod:`.evaluation` (quality metrics) and :mod:`.synthetic` (captures with ground truth), and the
shared value types (:mod:`.types`), rotations and stamp order. Nothing under this package imports
rclpy; the nodes, the offline runner, the tests and the benchmarks all call these modules.
"""
