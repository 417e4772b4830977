"""Layer 0: what every stage shares — errors, atomic file I/O, paths, the 18 keypoints, rotations, motion types.

Imports nothing else of the SDK.
"""
