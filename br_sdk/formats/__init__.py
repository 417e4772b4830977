"""Robot motion export to the formats of the motion-tracking frameworks (BeyondMimic, mjlab, holosoma, ProtoMotions,
GMR): :func:`export_motion`, :data:`FORMATS`, and :func:`reference_track` (resampling, MuJoCo body poses,
velocities)."""
from __future__ import annotations

from br_sdk.formats.track import ReferenceTrack, reference_track
from br_sdk.formats.writers import FORMATS, export_motion, export_track

__all__ = ["FORMATS", "ReferenceTrack", "export_motion", "export_track", "reference_track"]
