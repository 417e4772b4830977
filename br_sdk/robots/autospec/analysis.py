"""Find a humanoid's limbs, keypoints, feet and standing pose from its compiled model (tree + geometry).

The analysis, in order (all at the zero pose, canonical frame Z up):

1. **Legs**: the bodies whose geometry reaches (within 3 % of the robot's height) the lowest point; the pair of
   them whose chains from their common ancestor are longest and carry ≥ 3 movable joints each are the legs.
   Their common ancestor is the pelvis link; the lateral axis is the horizontal line between the two feet.
2. **Facing**: the foot geometry extends further in front of the ankle than behind it (toe vs heel); forward is
   that horizontal direction, left = up × forward. A robot not facing +x gets a yaw ``root_quat`` that turns
   it to +x (the SDK's convention), and the analysis is redone in that frame.
3. **Arms**: outside the legs, the pair of leaves on opposite sides (|lateral| > 5 % of the height) whose chains
   from their common ancestor are longest (≥ 15 % of the height, ≥ 2 movable joints each). Their common
   ancestor is the torso link. A single low pair with no second pair is legs when it hangs from the bottom of
   the rest of the body and arms when it hangs from its top — which makes partial robots explicit.
4. **Joints along each chain, by position and axis**: knee = the pitch (lateral-axis) joint nearest the middle
   of the leg; hip pitch above it, ankle pitch below it; elbow = the first joint past 25 % of the arm's reach
   whose axis is perpendicular to the upper arm; shoulder = on the abduction (forward-axis) joint, closest to
   the upper-arm twist axis; wrist = the first joint past the elbow whose axis is perpendicular to the forearm
   (none: the distal end of the forearm's collision geometry); hand = beyond the wrist along the forearm.
5. **Pose**: knees bent 0.3 rad (sign by FK: the ankle moves back), hip/ankle joints by least squares so the
   sole keeps its zero-pose orientation and the ankle stays under the hip; arms down (upper arm 10° out,
   forearm 15° forward) by least squares over the arm joints within limits from several starts (so T-pose and
   arms-forward zero poses come down too); ``root_height`` puts the lowest sole point on z = 0.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.optimize import least_squares

from br_sdk.core.keypoints import KEYPOINTS
from br_sdk.robots.autospec.geometry import ZeroPose, closest_point_on_line, rotvec_error, yaw_quat

KNEE_BEND = 0.3
"""Nominal knee flexion (rad)."""
UPPER_ARM_OUT = np.radians(10.0)
FOREARM_FWD = np.radians(15.0)
FOREARM_OUT = np.radians(9.0)
"""Arms-down targets: upper arm 10° out from vertical, forearm 15° forward and 9° out (the built-ins' poses)."""
LEG_KEYPOINTS = tuple(f"{s}_{p}" for s in ("left", "right") for p in ("hip", "knee", "ankle", "foot"))
ARM_KEYPOINTS = tuple(f"{s}_{p}" for s in ("left", "right") for p in ("shoulder", "elbow", "wrist", "hand"))


@dataclass
class Guess:
    """One derived field: its value, how it was found, and how sure the analysis is (high/medium/low)."""

    field: str
    value: object
    method: str
    confidence: str = "high"
    notes: list[str] = field(default_factory=list)

    @property
    def needs_review(self) -> bool:
        return self.confidence != "high" or bool(self.notes)

    def to_dict(self) -> dict:
        return {"field": self.field, "value": self.value, "method": self.method, "confidence": self.confidence,
                "notes": self.notes, "needs_review": self.needs_review}


@dataclass
class Point:
    """A keypoint proposal: ``link`` + ``offset`` (m, link frame) and its provenance."""

    link: str
    offset: np.ndarray
    method: str
    confidence: str = "high"
    notes: list[str] = field(default_factory=list)


class Missing(Exception):
    """Raised inside the analysis: keypoints that cannot be placed, and why (turned into a user error)."""

    def __init__(self, keypoints: list[str], why: str) -> None:
        self.keypoints = keypoints
        self.why = why
        super().__init__(why)


# ---------------------------------------------------------------------------------------------- name hints
_TOKEN = re.compile(r"[A-Z]?[a-z]+|[A-Z]+(?![a-z])|\d+")
_WORDS = {
    "knee": ("knee", "shank", "calf", "tibia", "shin"), "elbow": ("elbow", "forearm"),
    "hip": ("hip", "thigh", "femur"), "ankle": ("ankle", "foot", "talus"), "wrist": ("wrist", "hand"),
    "shoulder": ("shoulder", "scap", "clav"),
}


def tokens(name: str) -> list[str]:
    """Lower-case tokens of a name: ``l_leg_hpy`` → l, leg, hpy; ``LHipYaw`` → l, hip, yaw."""
    return [t.lower() for part in re.split(r"[^A-Za-z0-9]+", name) for t in _TOKEN.findall(part)]


def side_hint(names: list[str]) -> str | None:
    """``left`` / ``right`` when the names say so by majority (left, l, L…), else None."""
    votes = {"left": 0, "right": 0}
    for n in names:
        t = set(tokens(n))
        votes["left"] += bool(t & {"left", "l", "lft"})
        votes["right"] += bool(t & {"right", "r", "rgt"})
    if votes["left"] == votes["right"]:
        return None
    return max(votes, key=votes.get)


def word_hint(name: str) -> str | None:
    """The limb part a name suggests (knee, elbow, hip, ankle, wrist, shoulder), or None."""
    low = name.lower()
    for part, words in _WORDS.items():
        if any(w in low for w in words):
            return part
    return None


# ------------------------------------------------------------------------------------------------- analysis
@dataclass
class Limb:
    """A limb chain: ``bodies`` from the first body below ``top`` to ``end``; its movable ``joints`` in order."""

    side: str
    top: int
    end: int
    bodies: list[int]
    joints: list[int]


class Analysis:
    """The auto-spec analysis of one compiled model (see the module docstring)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.m = model
        self.guesses: list[Guess] = []
        z = ZeroPose(model)
        pts = z.all_points()
        if not len(pts):
            raise Missing(list(KEYPOINTS), "the description has no geometry to analyse")
        self.height = float(pts[:, 2].max() - pts[:, 2].min())
        self.root = 1
        legs, arms, lat = self._find_limbs(z)
        self.facing, self.root_quat, facing_conf, facing_note = self._facing(z, legs, lat)
        self.z = z = ZeroPose(model, self.root_quat)  # redo in the frame where the robot faces +x
        self.fwd, self.left, self.up = np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])
        self.guesses.append(Guess("facing", self.facing, facing_note, facing_conf))
        missing = []
        if legs is None:
            missing += [k for k in KEYPOINTS if k in LEG_KEYPOINTS]
        if arms is None:
            missing += [k for k in KEYPOINTS if k in ARM_KEYPOINTS]
        if missing:
            why = []
            if legs is None:
                why.append("no leg pair: no two chains of ≥ 3 movable joints end at the robot's lowest point "
                           "and hang from the bottom of the body")
            if arms is None:
                why.append("no arm pair: no two chains of ≥ 2 movable joints reach out on the robot's left and "
                           "right from the upper body")
            raise Missing(missing, "; ".join(why))
        self.legs = {s: self._limb(z, s, legs) for s in ("left", "right")}
        self.arms = {s: self._limb(z, s, arms) for s in ("left", "right")}
        self.pelvis_link = self.legs["left"].top
        self.torso_link = self.arms["left"].top
        self.points: dict[str, Point] = {}
        self.feet: dict[str, tuple[str, list[np.ndarray], Point]] = {}
        for s in ("left", "right"):
            self._place_leg(s)
            self._place_arm(s)
        self._side_hints()

    # ---------------------------------------------------------------------------------------------- limbs
    def _pair(self, z: ZeroPose, cands: list[int], min_joints: int, min_len: float,
              lat: np.ndarray | None = None, tau: float = 0.0) -> tuple[int, int, int] | None:
        """Best (a, b, lca) pair of candidate end bodies: longest min chain from their common ancestor."""
        best, score = None, -1.0
        for i, a in enumerate(cands):
            for b in cands[i + 1:]:
                if lat is not None and not ((z.xpos[a] - z.xpos[self.root]) @ lat
                                            * ((z.xpos[b] - z.xpos[self.root]) @ lat) < 0):
                    continue
                if lat is not None and min(abs((z.xpos[x] - z.xpos[self.root]) @ lat) for x in (a, b)) < tau:
                    continue
                c = z.lca(a, b)
                if c == 0 or c in (a, b):
                    continue
                na, nb = z.movable_count(z.path(a, c)), z.movable_count(z.path(b, c))
                if min(na, nb) < min_joints:
                    continue
                s = min(z.path_length(c, a), z.path_length(c, b))
                if s >= min_len and s > score:
                    best, score = (a, b, c), s
        return best

    def _find_limbs(self, z: ZeroPose) -> tuple[tuple | None, tuple | None, np.ndarray]:
        nb = self.m.nbody
        minz = {b: float(p[:, 2].min()) for b in range(1, nb) if len(p := z.points(b))}
        z0 = min(minz.values())
        low = [b for b, v in minz.items() if v < z0 + 0.03 * self.height]
        low_pair = self._pair(z, low, 3, 0.15 * self.height)
        if low_pair:
            pa, pb = (z.points(x)[:, 2].argmin() for x in low_pair[:2])
            sep = z.points(low_pair[0])[pa] - z.points(low_pair[1])[pb]
            sep[2] = 0.0
            lat = sep / max(np.linalg.norm(sep), 1e-9)
        else:  # principal horizontal axis of the geometry (shoulder width beats depth)
            p = z.all_points()[:, :2]
            _, v = np.linalg.eigh(np.cov((p - p.mean(0)).T))
            lat = np.array([*v[:, -1], 0.0])
        excluded = set()
        if low_pair:
            for x in low_pair[:2]:
                excluded |= set(z.subtree(z.path(x, low_pair[2])[0]))
        leaves = [b for b in z.leaves() if b not in excluded]
        arm_pair = self._pair(z, leaves, 2, 0.15 * self.height, lat, 0.05 * self.height)
        legs, arms = low_pair, arm_pair
        if low_pair and not arm_pair:
            # One pair only: legs hang from the bottom of the rest of the body, arms from its top.
            core = [b for b in range(1, nb) if b not in excluded]
            cp = z.points(core)
            first = [z.path(x, low_pair[2])[0] for x in low_pair[:2]]
            attach = np.mean([z.xpos[f][2] for f in first])
            if len(cp) and attach > 0.5 * (cp[:, 2].min() + cp[:, 2].max()):
                legs, arms = None, low_pair
        return legs, arms, lat

    def _facing(self, z: ZeroPose, legs: tuple | None, lat: np.ndarray) -> tuple[str, np.ndarray, str, str]:
        u = np.cross([0.0, 0.0, 1.0], lat)
        if legs is None:
            return "+x", np.array([1.0, 0, 0, 0]), "low", "no feet to tell the facing from: +x assumed"
        ahead = behind = 0.0
        for end in legs[:2]:
            while z.children[end]:
                kids = {c: float(p[:, 2].min()) if len(p := z.points(z.subtree(c))) else np.inf
                        for c in z.children[end]}
                end = min(kids, key=kids.get)
            foot = z.segment(z.segment_head(end))
            pts = z.points(foot, "collision")
            js = [j for b in z.path(end, legs[2]) for j in z.body_joints(b)]
            ankle = z.anchor[js[-1]] if js else z.xpos[end]
            proj = (pts - ankle) @ u
            ahead += proj.max()
            behind += -proj.min()
        fwd = u if ahead >= behind else -u
        ratio = max(ahead, behind) / max(min(ahead, behind), 1e-6)
        conf = "high" if ratio > 1.4 else "medium" if ratio > 1.1 else "low"
        knee = self._knee_cue(z, legs, lat, u)
        extra = ""
        if knee is not None:
            kf = -u if knee > 0 else u  # a bending knee swings the foot backwards
            if kf @ fwd > 0:
                conf, extra = ("high" if ratio > 1.1 else "medium"), "; the knees bend the feet backwards (agrees)"
            elif ratio < 1.5:
                fwd, conf = kf, "medium"
                extra = "; toe/heel lengths are close, so the knees' bending direction decided"
            else:
                conf, extra = "low", "; but the knees bend the feet forwards: check the facing"
        ang = float(np.arctan2(fwd[1], fwd[0]))
        snapped = round(ang / (np.pi / 2)) * (np.pi / 2)
        if abs(ang - snapped) < np.radians(20):
            ang = snapped
        else:
            conf = "low" if conf == "low" else "medium"
        labels = {0: "+x", 1: "+y", 2: "-x", -2: "-x", -1: "-y"}
        k = round(ang / (np.pi / 2))
        facing = labels.get(k, "+x") if abs(ang - k * np.pi / 2) < 1e-9 else f"{np.degrees(ang):.0f} deg from +x"
        note = (f"foot geometry reaches {max(ahead, behind) / 2:.3f} m one way from the ankles and "
                f"{min(ahead, behind) / 2:.3f} m the other{extra}: the description faces {facing}")
        if facing != "+x":
            note += "; nominal.root_quat turns it to face +x"
        return facing, yaw_quat(-ang), conf, note

    def _knee_cue(self, z: ZeroPose, legs: tuple, lat: np.ndarray, u: np.ndarray) -> float | None:
        """Mean foot displacement (m) along ``u`` when each leg's mid-leg pitch joint bends into its larger range."""
        d = mujoco.MjData(self.m)
        moves = []
        for end in legs[:2]:
            js = [j for b in z.path(end, legs[2]) for j in z.body_joints(b)]
            if len(js) < 3:
                continue
            top, bot = z.anchor[js[0]][2], z.points(end)[:, 2].min() if len(z.points(end)) else z.xpos[end][2]
            mid = [j for j in js if abs(z.axis[j] @ lat) > 0.7 and 0.25 <= (top - z.anchor[j][2]) / max(top - bot, 1e-6)
                   <= 0.8]
            if not mid:
                continue
            j = mid[0]
            lo, hi = z.limits(j)
            q = 0.5 if hi >= -lo else -0.5
            d.qpos[:] = 0.0
            d.qpos[3] = 1.0
            mujoco.mj_kinematics(self.m, d)
            before = d.xpos[end].copy()
            d.qpos[self.m.jnt_qposadr[j]] = q
            mujoco.mj_kinematics(self.m, d)
            moves.append(float((d.xpos[end] - before) @ u))
        return float(np.mean(moves)) if moves and abs(np.mean(moves)) > 1e-3 else None

    def _limb(self, z: ZeroPose, side: str, pair: tuple[int, int, int]) -> Limb:
        """The ``side`` chain of a pair, re-identified in the canonical frame (left = +y)."""
        a, b, top = pair
        ya, yb = (z.xpos[x][1] - z.xpos[self.root][1] for x in (a, b))
        if abs(ya - yb) < 1e-6:  # ends on the mid-plane: fall back to the whole subtree's geometry
            ya, yb = (z.points(z.subtree(z.path(x, top)[0]))[:, 1].mean() for x in (a, b))
        end = (a if ya > yb else b) if side == "left" else (b if ya > yb else a)
        bodies = z.path(end, top)
        return Limb(side, top, end, bodies, [j for x in bodies for j in z.body_joints(x)])

    # ----------------------------------------------------------------------------------------------- legs
    def _place_leg(self, s: str) -> None:
        z, limb = self.z, self.legs[s]
        while z.children[limb.end]:  # extend to the lowest leaf: the end found may sit above the sole link
            kids = {c: float(p[:, 2].min()) if len(p := z.points(z.subtree(c))) else np.inf
                    for c in z.children[limb.end]}
            limb.end = min(kids, key=kids.get)
            limb.bodies.append(limb.end)
        segz = {b: float(p[:, 2].min()) if len(p := z.points(z.segment(b))) else np.inf for b in limb.bodies}
        lowest = min(segz.values())
        foot = next(b for b in limb.bodies if segz[b] < lowest + 0.01)
        foot = z.segment_head(foot)
        idx = limb.bodies.index(foot)
        limb.bodies = limb.bodies[: idx + 1]
        limb.joints = [j for x in limb.bodies for j in z.body_joints(x)]
        js = limb.joints
        if len(js) < 3:
            raise Missing([f"{s}_{p}" for p in ("hip", "knee", "ankle", "foot")],
                          f"the {s} leg has {len(js)} movable joints; hip, knee and ankle need at least 3")
        top = z.anchor[js[0]][2]
        length = max(top - lowest, 1e-6)
        frac = {j: (top - z.anchor[j][2]) / length for j in js}
        pitch = [j for j in js if abs(z.axis[j] @ self.left) > 0.7]
        mid = [j for j in pitch if 0.25 <= frac[j] <= 0.8]
        if mid:
            knee, kconf = min(mid, key=lambda j: abs(frac[j] - 0.5)), "high"
        else:
            inner = js[1:-1] or js
            knee, kconf = min(inner, key=lambda j: abs(frac[j] - 0.5)), "low"
        k = js.index(knee)
        hips, ankles = js[:k], js[k + 1:]
        hip_p = [j for j in hips if j in pitch]
        hip = hip_p[-1] if hip_p else (hips[0] if hips else js[0])
        ank_p = [j for j in ankles if j in pitch]
        ankle = ank_p[0] if ank_p else (ankles[0] if ankles else None)
        pts = self.points
        pts[f"{s}_knee"] = self._joint_point(knee, f"knee: pitch joint {z.joint_name(knee)} at {frac[knee]:.0%} of "
                                             "the leg's height, joint centre", kconf, "knee")
        # hip: on the hip pitch axis, at the knee centre's lateral position
        a, ax = z.anchor[hip], z.axis[hip]
        kc = z.anchor[knee]
        p = a + ((kc - a) @ self.left) / (ax @ self.left) * ax if abs(ax @ self.left) > 0.5 else a
        hb = int(self.m.jnt_bodyid[hip])
        pts[f"{s}_hip"] = Point(z.body_name(hb), z.to_local(hb, p),
                                f"hip: on the hip pitch axis ({z.joint_name(hip)}) at the knee centre's lateral "
                                "position", "high" if hip_p else "low")
        self._hint(pts[f"{s}_hip"], hip, "hip")
        if ankle is not None:
            pts[f"{s}_ankle"] = self._joint_point(
                ankle, f"ankle: {'pitch' if ank_p else 'first'} joint below the knee ({z.joint_name(ankle)}), joint "
                "centre", "high" if ank_p else "medium", "ankle")
        else:
            pts[f"{s}_ankle"] = Point(z.body_name(foot), np.zeros(3), "ankle: no joint below the knee: origin of the "
                                      "foot link", "low")
        # foot: sole box of the foot segment's collision geometry, in the canonical axes
        seg = z.segment(foot)
        sole = z.points(seg, "collision")
        conf = "high" if z.has_collision(seg) else "medium"
        lo, hi = sole.min(0), sole.max(0)
        corners = [np.array([x, y, lo[2]]) for x in (hi[0], lo[0]) for y in (hi[1], lo[1])]
        toe = np.array([hi[0], 0.5 * (lo[1] + hi[1]), lo[2]])
        name = z.body_name(foot)
        notes = [] if conf == "high" else ["the foot has no collision geometry: its visual geometry was used"]
        pts[f"{s}_foot"] = Point(name, z.to_local(foot, toe), "toe: front-bottom-centre of the foot link's "
                                 "collision geometry (sole plane)", conf, notes)
        self.feet[s] = (name, [z.to_local(foot, c) for c in corners],
                        Point(name, np.zeros(3), "sole corners (front-left, front-right, back-left, back-right) of "
                              "the foot collision geometry's bounding box at its bottom, link frame", conf, notes))
        self.legs[s] = limb
        self.leg_roles = getattr(self, "leg_roles", {})
        self.leg_roles[s] = {"hip": hip, "knee": knee, "ankle": ankle}

    def _joint_point(self, j: int, method: str, conf: str, part: str) -> Point:
        b = int(self.m.jnt_bodyid[j])
        pt = Point(self.z.body_name(b), self.z.to_local(b, self.z.anchor[j]), method, conf)
        self._hint(pt, j, part)
        return pt

    def _hint(self, pt: Point, j: int, part: str) -> None:
        names = [self.z.joint_name(j), pt.link]
        said = {word_hint(n) for n in names} - {None}
        if said and part not in said and not (part == "ankle" and "knee" not in said and "hip" not in said):
            pt.notes.append(f"names suggest {', '.join(sorted(said))} ({', '.join(names)}); geometry decided")
            if pt.confidence == "high":
                pt.confidence = "medium"

    # ----------------------------------------------------------------------------------------------- arms
    def _place_arm(self, s: str) -> None:
        """Shoulder, elbow, wrist and hand keypoints of arm ``s`` ("left"/"right") into ``self.points``, from the
        arm's joint axes and geometry in the zero pose (metres, world frame of :class:`ZeroPose`); the joints that
        took each role into ``self.arm_roles[s]`` (wrist None: the arm has no wrist joint)."""
        z = self.z
        hand, js = self._arm_joints(s)
        reach_pts = z.points(z.subtree(hand))
        p0 = z.anchor[js[0]]
        end = reach_pts[np.argmax(np.linalg.norm(reach_pts - p0, axis=1))] if len(reach_pts) else z.xpos[hand]
        reach = float(np.linalg.norm(end - p0))
        elbow = self._find_elbow(s, js, p0, end, reach)
        roll = self._place_shoulder(s, js, elbow, p0, reach)
        self.points[f"{s}_elbow"] = self._joint_point(elbow, f"elbow: first joint across the arm past the upper-arm "
                                                      f"twist (or past 20 % of the reach) ({z.joint_name(elbow)}), "
                                                      "joint centre", "high", "elbow")
        wrist, hp, how, conf, segs = self._place_wrist(s, js, elbow, end, reach_pts)
        self.points[f"{s}_hand"] = self._hand_point(hand, segs, hp, how, conf)
        self.arm_roles = getattr(self, "arm_roles", {})
        self.arm_roles[s] = {"shoulder": roll, "elbow": elbow, "wrist": wrist}

    def _arm_joints(self, s: str) -> tuple[int, list[int]]:
        """The hand body of arm ``s`` (the first body, ≥ 2 movable joints in, that branches into several jointed
        sub-chains; else the chain's last) and the arm's movable joints up to it [J ≥ 2], shoulder first. Trims
        ``self.arms[s]`` to the hand; raises :class:`Missing` with fewer than two joints."""
        z, limb = self.z, self.arms[s]
        hand = limb.bodies[-1]
        count = 0
        for b in limb.bodies:
            count += len(z.body_joints(b))
            branching = [c for c in z.children[b] if z.movable_count(z.subtree(c)) > 0]
            if count >= 2 and len(branching) >= 2:
                hand = b
                break
        hand = z.segment_head(hand)
        limb.bodies = limb.bodies[: limb.bodies.index(hand) + 1]
        limb.joints = js = [j for x in limb.bodies for j in z.body_joints(x)]
        if len(js) < 2:
            raise Missing([f"{s}_{p}" for p in ("shoulder", "elbow", "wrist", "hand")],
                          f"the {s} arm has {len(js)} movable joint(s); shoulder and elbow need 2")
        return hand, js

    def _along(self, j: int, target: np.ndarray) -> float:
        """|cos| of the angle between joint ``j``'s axis and the line from its anchor to ``target`` [3] (m)."""
        v = target - self.z.anchor[j]
        return abs(self.z.axis[j] @ v) / max(np.linalg.norm(v), 1e-9)

    def _find_elbow(self, s: str, js: list[int], p0: np.ndarray, end: np.ndarray, reach: float) -> int:
        """The elbow of arm ``s``: the first joint across the arm (not a twist) past an upper-arm twist, else past
        20 % of the ``reach`` (m, from the shoulder's anchor ``p0`` [3] to the arm's far point ``end`` [3])."""
        z = self.z
        frac = {j: float(np.linalg.norm(z.anchor[j] - p0)) / max(reach, 1e-6) for j in js}

        def next_anchor(j: int) -> np.ndarray:
            rest = [z.anchor[i] for i in js[js.index(j) + 1:]
                    if np.linalg.norm(z.anchor[i] - z.anchor[j]) > 0.1 * reach]
            return rest[0] if rest else end

        # an upper-arm twist: axis along the arm to the next joint, and roughly towards the hand
        twists = [j for j in js if frac[j] < 0.5 and self._along(j, next_anchor(j)) > 0.8
                  and self._along(j, end) > 0.4]
        cands = [j for j in js[1:] if self._along(j, next_anchor(j)) < 0.5 and frac[j] >= 0.15]
        after = [j for j in cands if twists and js.index(j) > js.index(twists[0])]
        elbow = after[0] if after else next((j for j in cands if frac[j] >= 0.2), None)
        if elbow is None:
            raise Missing([f"{s}_{p}" for p in ("elbow", "wrist", "hand")],
                          f"the {s} arm has no joint past its shoulder whose axis is perpendicular to "
                          "the upper arm (no elbow)")
        return elbow

    def _place_shoulder(self, s: str, js: list[int], elbow: int, p0: np.ndarray, reach: float) -> int:
        """The shoulder keypoint of arm ``s``: on the abduction axis (the shoulder joint across the upper arm most
        aligned with forward) at its closest point to the upper-arm twist's axis (or the upper arm's line), kept
        within 10 % of ``reach`` (m) of that joint's anchor. Returns the abduction joint."""
        z = self.z
        k = js.index(elbow)
        upper = z.anchor[elbow] - p0
        upper /= np.linalg.norm(upper)
        shoulders = js[:k]
        cand = [j for j in shoulders if abs(z.axis[j] @ upper) < 0.7]
        roll = max(cand, key=lambda j: abs(z.axis[j] @ self.fwd)) if cand else shoulders[-1]
        twist = [j for j in js[js.index(roll) + 1:k] if abs(z.axis[j] @ upper) > 0.7]
        if twist:
            p = closest_point_on_line(z.anchor[roll], z.axis[roll], z.anchor[twist[0]], z.axis[twist[0]])
        else:
            p = closest_point_on_line(z.anchor[roll], z.axis[roll], z.anchor[elbow], upper)
        if np.linalg.norm(p - z.anchor[roll]) > 0.1 * reach:
            p = z.anchor[roll]
        rb = int(self.m.jnt_bodyid[roll])
        sh = Point(z.body_name(rb), z.to_local(rb, p),
                   f"shoulder: on the abduction axis ({z.joint_name(roll)}) closest to the upper-arm axis"
                   + (f" ({z.joint_name(twist[0])})" if twist else ""),
                   "high" if cand and abs(z.axis[roll] @ self.fwd) > 0.7 else "medium")
        self._hint(sh, roll, "shoulder")
        self.points[f"{s}_shoulder"] = sh
        return roll

    def _place_wrist(self, s: str, js: list[int], elbow: int, end: np.ndarray, reach_pts: np.ndarray
                     ) -> tuple[int | None, np.ndarray, str, str, list[int]]:
        """The wrist keypoint of arm ``s`` into ``self.points``: the first joint past the elbow across the forearm
        (a far forearm twist otherwise), or from the forearm's geometry when there is none (``end`` [3] the arm's far
        point, ``reach_pts`` [N, 3] its geometry, m). Returns (wrist joint or None, the hand point [3] (m, world),
        how it was found, its confidence, the candidate bodies of the hand keypoint)."""
        z = self.z
        k = js.index(elbow)
        pe = z.anchor[elbow]
        fore = end - pe
        fore /= np.linalg.norm(fore)
        distal = [j for j in js[k + 1:] if np.linalg.norm(z.anchor[j] - pe) > 0.25 * np.linalg.norm(end - pe)]
        wrist = next((j for j in distal if abs(z.axis[j] @ fore) < 0.5), None)
        wconf, wway = "high", "with an axis across the forearm"
        if wrist is None and distal:  # only a forearm twist at the far end: its centre is the wrist
            wrist, wconf, wway = distal[0], "medium", "(a twist about the forearm; no joint across it)"
        if wrist is not None:
            return (wrist, *self._hand_past_wrist(s, wrist, pe, wway, wconf))
        return (None, *self._wrist_from_geometry(s, elbow, pe, fore, reach_pts))

    def _hand_past_wrist(self, s: str, wrist: int, pe: np.ndarray, wway: str, wconf: str
                         ) -> tuple[np.ndarray, str, str, list[int]]:
        """Arm ``s`` with a wrist joint: the wrist keypoint at its centre (``wway``/``wconf``: how it was chosen and
        how sure), the hand on the forearm axis (elbow ``pe`` [3] → wrist) half the geometry past the wrist, at least
        0.35 × the forearm (m). Returns (hand point [3], how, confidence, candidate bodies)."""
        z, limb = self.z, self.arms[s]
        pw = z.anchor[wrist]
        self.points[f"{s}_wrist"] = self._joint_point(
            wrist, f"wrist: first joint past the elbow {wway} ({z.joint_name(wrist)}), joint centre", wconf, "wrist")
        fore = pw - pe
        fore /= np.linalg.norm(fore)
        wb = int(self.m.jnt_bodyid[wrist])
        beyond = z.points(z.subtree(wb))
        far = float(((beyond - pw) @ fore).max()) if len(beyond) else 0.0
        flen = float(np.linalg.norm(pw - pe))
        d = max(0.5 * far, 0.35 * flen)
        hp = pw + d * fore
        how = (f"hand: on the forearm axis {d:.3f} m beyond the wrist (half the {far:.3f} m of geometry past "
               f"the wrist, at least 0.35 × the forearm)")
        conf = "high" if 0.5 * far >= 0.35 * flen else "medium"
        segs = [b for b in z.subtree(wb) if b in limb.bodies or z.segment_head(b) in limb.bodies]
        return hp, how, conf, segs

    def _wrist_from_geometry(self, s: str, elbow: int, pe: np.ndarray, fore: np.ndarray, reach_pts: np.ndarray
                             ) -> tuple[np.ndarray, str, str, list[int]]:
        """Arm ``s`` without a wrist joint: wrist and hand along the forearm direction ``fore`` [3] (unit) from the
        elbow ``pe`` [3] (m), from a compact hand collision geom at the forearm's end, else the far end of the
        forearm's collision geometry, else the reach of its visual geometry ``reach_pts`` [N, 3]. Sets the wrist
        keypoint; returns (hand point [3], how, confidence, candidate bodies)."""
        z, limb = self.z, self.arms[s]
        eb = int(self.m.jnt_bodyid[elbow])
        seg = z.segment(eb)
        gs = [g for g in range(self.m.ngeom) if self.m.geom_bodyid[g] in seg and z.is_collision(g)
              and len(z.geom_points(g))]
        iv = {g: ((z.geom_points(g) - pe) @ fore) for g in gs}
        far = float(((reach_pts - pe) @ fore).max())
        last = max(gs, key=lambda g: iv[g].max()) if gs else None
        if last is not None and len(gs) > 1 and iv[last].min() > 0.6 * iv[last].max():
            # a compact collision geom at the end of the forearm: the hand; the wrist where it begins
            hd = float((z.d.geom_xpos[last] - pe) @ fore)
            wd = float(iv[last].min())
            how = (f"no wrist joint: centre of the hand collision geom at the end of the forearm, {hd:.3f} m "
                   "from the elbow")
            wway = "where the hand collision geom begins"
        elif gs and max(v.max() for v in iv.values()) > 0.5 * far:
            wd = float(max(v.max() for v in iv.values()))
            hd = max(far, wd + 0.03)
            how = f"no wrist joint: far end of the forearm/hand geometry, {hd:.3f} m from the elbow"
            wway = "distal end of the forearm collision geometry"
        else:  # no collision geometry along the forearm: from the visual geometry's reach alone
            wd, hd = 0.8 * far, 0.92 * far
            how = (f"no wrist joint and no forearm collision geometry: 92 % of the visual forearm's reach "
                   f"({far:.3f} m) from the elbow")
            wway = "80 % of the visual forearm's reach (no forearm collision geometry)"
        wd = min(wd, hd - 0.02)
        self.points[f"{s}_wrist"] = Point(z.body_name(eb), z.to_local(eb, pe + wd * fore),
                                          f"no wrist joint: {wway}, {wd:.3f} m from the elbow along the forearm",
                                          "medium")
        segs = [b for b in z.subtree(eb) if b in limb.bodies or z.segment_head(b) in limb.bodies]
        return pe + hd * fore, how, "medium", segs

    def _hand_point(self, hand: int, segs: list[int], hp: np.ndarray, how: str, conf: str) -> Point:
        """The hand keypoint at ``hp`` [3] (m, world) on the body of ``segs`` whose geometry lies nearest it (within
        0.1 mm of the nearest: the later body; no geometry: the ``hand`` body)."""
        z = self.z
        best, bd = hand, np.inf
        for b in segs:
            gp = z.points(b)
            dist = float(np.linalg.norm(gp - hp, axis=1).min()) if len(gp) else np.inf
            if dist <= bd + 1e-4:
                best, bd = b, dist
        return Point(z.body_name(best), z.to_local(best, hp), how, conf)

    def _side_hints(self) -> None:
        for s, limbs in (("left", (self.legs["left"], self.arms["left"])),
                         ("right", (self.legs["right"], self.arms["right"]))):
            for limb in limbs:
                names = [self.z.body_name(b) for b in limb.bodies] + [self.z.joint_name(j) for j in limb.joints]
                said = side_hint(names)
                if said and said != s:
                    for k, p in self.points.items():
                        if k.startswith(s) and p.link in names:
                            p.notes.append(f"names say {said}; geometry (+y is left when facing +x) says {s}")
                            p.confidence = "medium"

    # ------------------------------------------------------------------------------------------- the pose
    def dof_joints(self) -> list[int]:
        """Movable joints on the limbs and the spine (root → pelvis, root → torso); everything else is welded."""
        z = self.z
        keep: set[int] = set()
        for limb in (*self.legs.values(), *self.arms.values()):
            for b in [*z.path(limb.top, 0), *limb.bodies]:
                keep |= set(z.body_joints(b))
        return sorted(keep)

    # qpos helpers ------------------------------------------------------------------------------------------
    def _world(self, d: mujoco.MjData, pt: Point) -> np.ndarray:
        b = self.z.body_id(pt.link)
        return d.xpos[b] + d.xmat[b].reshape(3, 3) @ pt.offset

    def _fk(self, d: mujoco.MjData, q: dict[int, float]) -> None:
        d.qpos[:] = 0.0
        d.qpos[3:7] = self.root_quat
        for j, v in q.items():
            d.qpos[self.m.jnt_qposadr[j]] = v
        mujoco.mj_kinematics(self.m, d)

    def solve_pose(self) -> tuple[dict[int, float], float, list[Guess]]:
        """The nominal pose: {joint id: angle (rad)}, root height (m) and the guesses describing it."""
        z, m = self.z, self.m
        d = mujoco.MjData(m)
        q: dict[int, float] = {}
        for j in self.dof_joints():  # joints whose range excludes 0 sit at the nearest limit
            lo, hi = z.limits(j)
            q[j] = float(np.clip(0.0, lo, hi))
        notes = []
        for s in ("left", "right"):
            q.update(self._solve_leg(d, dict(q), s, notes))
        for s in ("left", "right"):
            q.update(self._solve_arm(d, dict(q), s, notes))
        self._fk(d, q)
        soles = np.array([d.xpos[z.body_id(self.feet[s][0])] + d.xmat[z.body_id(self.feet[s][0])].reshape(3, 3) @ c
                          for s in ("left", "right") for c in self.feet[s][1]])
        root_height = float(-soles[:, 2].min())
        self.nominal_data = d
        flat = float(max(np.ptp(soles[:4, 2]), np.ptp(soles[4:, 2])))
        guesses = [Guess("nominal.joints", {z.joint_name(j): round(v, 4) for j, v in q.items() if abs(v) > 1e-9},
                         f"knees bent {KNEE_BEND} rad (sign by FK: ankle moves back); hip/ankle joints by least "
                         "squares so each sole keeps its zero-pose orientation and the ankle stays under the hip; "
                         "arms down (upper arm 10° out, forearm 15° forward) by least squares within the limits",
                         "medium" if notes else "high", notes),
                   Guess("nominal.root_height", round(root_height, 4),
                         f"lowest sole point on z = 0 (sole flatness {flat * 1000:.1f} mm)",
                         "high" if flat < 0.003 else "medium")]
        return q, root_height, guesses

    def _solve_leg(self, d: mujoco.MjData, q: dict[int, float], s: str, notes: list[str]) -> dict[int, float]:
        z, roles = self.z, self.leg_roles[s]
        knee = roles["knee"]
        lo, hi = z.limits(knee)
        foot_b = z.body_id(self.feet[s][0])
        self._fk(d, q)
        ank0 = self._world(d, self.points[f"{s}_ankle"])
        best = None
        for sign in (1.0, -1.0):
            v = float(np.clip(sign * KNEE_BEND, lo, hi))
            if abs(v) < 1e-6:
                continue
            self._fk(d, {**q, knee: v})
            back = float((self._world(d, self.points[f"{s}_ankle"]) - ank0) @ self.fwd)
            if back < 0 and (best is None or abs(v) > abs(best)):
                best = v
        if best is None:
            notes.append(f"{s} knee ({z.joint_name(knee)}) cannot bend backwards within its limits: left at "
                         f"{q[knee]:.3f}")
            best = q[knee]
        elif abs(best) < KNEE_BEND - 1e-9:
            notes.append(f"{s} knee bend limited to {best:.3f} rad by its range")
        q[knee] = best
        self._fk(d, {j: 0.0 for j in q})
        r0 = d.xmat[foot_b].reshape(3, 3).copy()
        lat0 = float((self._world(d, self.points[f"{s}_ankle"]) - self._world(d, self.points[f"{s}_hip"])) @ self.left)
        hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
        free = [j for j in self.legs[s].joints if j != knee and int(self.m.jnt_type[j]) == hinge]
        if not free:
            return q
        bounds = np.array([z.limits(j) for j in free]).T

        def res(x: np.ndarray) -> np.ndarray:
            self._fk(d, {**q, **dict(zip(free, x, strict=True))})
            dv = self._world(d, self.points[f"{s}_ankle"]) - self._world(d, self.points[f"{s}_hip"])
            return np.concatenate([rotvec_error(r0, d.xmat[foot_b].reshape(3, 3)),
                                   [dv @ self.fwd, dv @ self.left - lat0], 1e-3 * x])

        x0 = np.clip([q[j] for j in free], bounds[0] + 1e-9, bounds[1] - 1e-9)
        sol = least_squares(res, x0, bounds=(bounds[0] - 1e-12, bounds[1] + 1e-12), xtol=1e-12, ftol=1e-12)
        if np.abs(sol.fun[:5]).max() > 2e-3:
            notes.append(f"{s} leg: sole level / ankle under hip met only to {np.abs(sol.fun[:5]).max():.4f}")
        q.update({j: float(np.clip(v, *z.limits(j))) for j, v in zip(free, sol.x, strict=True)})
        return q

    def _solve_arm(self, d: mujoco.MjData, q: dict[int, float], s: str, notes: list[str]) -> dict[int, float]:
        z, roles = self.z, self.arm_roles[s]
        js = self.arms[s].joints
        stop = js.index(roles["wrist"]) if roles["wrist"] is not None else len(js)
        free = [j for j in js[:stop] if int(self.m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE)]
        out = 1.0 if s == "left" else -1.0
        tu = np.array([0.0, out * np.sin(UPPER_ARM_OUT), -np.cos(UPPER_ARM_OUT)])
        tf = np.array([np.sin(FOREARM_FWD), out * np.sin(FOREARM_OUT), -np.cos(FOREARM_FWD)])
        tf /= np.linalg.norm(tf)
        sh, el, wr = (self.points[f"{s}_{p}"] for p in ("shoulder", "elbow", "wrist"))
        bounds = np.array([z.limits(j) for j in free]).T

        def res(x: np.ndarray) -> np.ndarray:
            self._fk(d, {**q, **dict(zip(free, x, strict=True))})
            a, b, c = self._world(d, sh), self._world(d, el), self._world(d, wr)
            u, f = b - a, c - b
            return np.concatenate([u / np.linalg.norm(u) - tu, f / np.linalg.norm(f) - tf, 0.02 * x])

        rng = np.random.default_rng(0)
        starts = [np.clip([q[j] for j in free], bounds[0], bounds[1])]
        starts += [rng.uniform(np.maximum(bounds[0], -2.5), np.minimum(bounds[1], 2.5)) for _ in range(8)]
        best = None
        for x0 in starts:
            sol = least_squares(res, x0, bounds=(bounds[0] - 1e-12, bounds[1] + 1e-12))
            if best is None or sol.cost < best.cost - 1e-9:
                best = sol
        err = float(np.abs(best.fun[:6]).max())
        if err > 0.15:
            notes.append(f"{s} arm: arms-down target met only to {err:.2f} (direction error); check the arm pose")
        q.update({j: float(np.clip(v, *z.limits(j))) for j, v in zip(free, best.x, strict=True)})
        return q

    def nominal_points(self, q: dict[int, float]) -> dict[str, np.ndarray]:
        """Pelvis (midpoint of the hips) and torso (2/3 up to the shoulder line, y = 0) keypoints at the pose."""
        z, d = self.z, mujoco.MjData(self.m)
        self._fk(d, q)
        w = {k: self._world(d, p) for k, p in self.points.items()}
        pelvis = 0.5 * (w["left_hip"] + w["right_hip"])
        torso = pelvis + 2.0 / 3.0 * (0.5 * (w["left_shoulder"] + w["right_shoulder"]) - pelvis)
        torso[1] = 0.0

        def local(link: int, p: np.ndarray) -> np.ndarray:
            return d.xmat[link].reshape(3, 3).T @ (p - d.xpos[link])

        self.points["pelvis"] = Point(z.body_name(self.pelvis_link), local(self.pelvis_link, pelvis),
                                      "midpoint of the two hip keypoints at the nominal pose; link: where the legs "
                                      "branch off", "high")
        self.points["torso"] = Point(z.body_name(self.torso_link), local(self.torso_link, torso),
                                     "on the mid-line (y = 0), 2/3 of the way from the pelvis keypoint to the "
                                     "shoulders' midpoint at the nominal pose; link: where the arms branch off", "high")
        return w
