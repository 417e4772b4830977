"""Human motion sources: BVH and ``.npz`` loaders, skeleton maps, foot contacts and the motion generator."""
from __future__ import annotations

from br_sdk.human.contacts import detect_contacts
from br_sdk.human.generator import MOTION_KINDS, generate_clip, generate_motions
from br_sdk.human.loader import load_bvh, load_motion, load_npz
from br_sdk.human.npz import save_motion_npz

__all__ = ["MOTION_KINDS", "detect_contacts", "generate_clip", "generate_motions", "load_bvh", "load_motion",
           "load_npz", "save_motion_npz"]
