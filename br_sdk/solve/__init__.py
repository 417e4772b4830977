"""Layer 3: compiled (numba) keypoint kinematics and the Gauss-Newton step, with the weights they share.

Imports :mod:`br_sdk.core` and :mod:`br_sdk.robots`.
"""
