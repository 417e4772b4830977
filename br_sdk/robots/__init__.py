"""Layer 2: a humanoid described once — spec (``embodiment.yaml``), assets, compiled MuJoCo model, torch FK,
registry, checks, automatic specs (:mod:`br_sdk.robots.autospec`), and the checks that a robot motion is its own.

Imports :mod:`br_sdk.core` and :mod:`br_sdk.human` (the targets a robot's proportions make of a human motion).
"""
