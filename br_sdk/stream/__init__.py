"""Streaming retargeting (``br_sdk.stream.open``): human frames in as they arrive, robot frames out a fixed number of
frames later (:mod:`br_sdk.stream.session`), and a UDP transport for it (:mod:`br_sdk.stream.transport`)."""
from br_sdk.stream.session import RobotFrame, StreamError, StreamOptions, StreamSession, frames_to_motion, open

__all__ = ["RobotFrame", "StreamError", "StreamOptions", "StreamSession", "frames_to_motion", "open"]
