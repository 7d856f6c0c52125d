"""Stage 4, behind the ``loose_limbed_model`` node: the Loose-Limbed model over time.

The model explains each frame's occupied voxels (:mod:`.loose_limbed`): its parts are predicted,
every voxel goes to the most likely part and each part is refitted to its voxels
(:mod:`.fitting`), new parts come from what it leaves unexplained, and the connections come from
where the parts' voxels touch (:mod:`.contacts`). Parameters in :mod:`.params`, published state
in :mod:`.state`, rotation helpers in :mod:`.geometry`.
"""

from vgd_ros.core.model.loose_limbed import LooseLimbedModel
from vgd_ros.core.model.params import LooseLimbedParams
from vgd_ros.core.model.state import ConnectionState, ModelState, PartState

__all__ = ["ConnectionState", "LooseLimbedModel", "LooseLimbedParams", "ModelState", "PartState"]
