"""Stage 1, behind the ``camera_ingest`` node: raw images to synchronized foreground sets.

Each camera's images go through a per-pixel background model (:mod:`.background`) that gives a
foreground probability; the multi-view synchronizer (:mod:`.sync`, ROS' ApproximateTime policy)
groups one image per camera into a set; :class:`IngestStage` (:mod:`.silhouettes`) joins the two
and hands out :class:`~vgd_ros.core.types.Silhouettes`.
"""

from vgd_ros.core.ingest.background import BackgroundModel, BackgroundParams
from vgd_ros.core.ingest.silhouettes import IngestParams, IngestStage
from vgd_ros.core.ingest.sync import MultiViewSynchronizer, SyncedSet

__all__ = [
    "BackgroundModel",
    "BackgroundParams",
    "IngestParams",
    "IngestStage",
    "MultiViewSynchronizer",
    "SyncedSet",
]
