"""Layer 2: the networks — the shared motion model and per-robot heads, their input features, training losses.

Imports :mod:`br_sdk.core` and :mod:`br_sdk.human`.
"""
