"""vgd_ros: Volume Geometric Decomposition of multi-view captures, as a ROS 2 node graph."""

import os

# Each node (and the offline runner) is a single-threaded pipeline stage, and the graph runs
# several of them side by side. A multi-threaded BLAS then fights the other stages for the same
# cores: the voxel-table projection, an (N, 3) @ (3, 3) product, ran 10x slower with OpenBLAS's
# threads on a busy 2-core machine than with one. The default is one BLAS thread; an explicit
# setting in the environment wins. It only takes effect if numpy is not imported yet.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

__version__ = "0.1.0"
