"""Stage 4, behind the ``loose_limbed_model`` node: the Loose-Limbed model over time.

Parts (ellipsoids with a pose belief) and connections (joints with a pairwise potential) refined
frame by frame (:mod:`.loose_limbed`), with the pose and message-passing maths in
:mod:`.geometry` and each voxel's part label in :mod:`.motion_labels`.
"""

from vgd_ros.core.model.loose_limbed import LooseLimbedModel, LooseLimbedParams, ModelState

__all__ = ["LooseLimbedModel", "LooseLimbedParams", "ModelState"]
