"""The one place where rclpy messages and core types meet: ``*_to_msg`` / ``*_from_msg``.

Submodules by message family: :mod:`.camera` (stamps, images, calibration, silhouettes),
:mod:`.grid` (occupancy grids and point clouds), :mod:`.parts` (ellipsoids, joints, markers,
the Loose-Limbed model) and :mod:`.ground_truth` (synthetic ground truth).
"""
