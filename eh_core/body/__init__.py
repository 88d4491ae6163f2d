"""Body models behind one interface (interface.BodyModel): Anny by default, SMPL from user files.

Nothing that fits or evaluates meshes depends on which one it gets. AnnyBody needs the ``anny``
wheel (and builds its cache on first use); SMPLBody needs ``smplx`` and a user's SMPL model file.
Both are imported lazily so that importing this package stays cheap.
"""

from eh_core.body.interface import COCO17, BodyModel, BodyParams, default_device, place, rotvec_to_matrix

__all__ = ["COCO17", "BodyModel", "BodyParams", "default_device", "place", "rotvec_to_matrix"]
