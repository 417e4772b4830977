"""Robot motion export to the formats of the motion-tracking frameworks (BeyondMimic, mjlab, holosoma, ProtoMotions,
GMR): :func:`export_motion`, :data:`FORMATS`, :func:`reference_track` (resampling, MuJoCo body poses, velocities)
and :mod:`br_sdk.formats.bodies` (the bodies the positional trackers index, in their order)."""
from __future__ import annotations

from br_sdk.formats.track import ReferenceTrack, reference_track
from br_sdk.formats.writers import FORMATS, Exported, export_motion, export_track

__all__ = ["FORMATS", "Exported", "ReferenceTrack", "export_motion", "export_track", "reference_track"]
