"""``br-sdk check``: is an embodiment sound before any training?

Each check returns a :class:`CheckResult` with a measured value and its threshold, so ``--json`` users
see how close to failing a robot is.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np
import torch

from br_sdk.core.keypoints import KEYPOINTS
from br_sdk.retargeting import ik
from br_sdk.robots.embodiment import Embodiment, mj_points, random_configurations

FK_PARITY_TOL_M = 1e-5
"""Torch FK vs MuJoCo ``mj_kinematics``, max abs difference over keypoints and configurations."""
DISTINCT_MIN_M = 0.01
"""Any two keypoints at the nominal pose at least this far apart."""
SOLE_GROUND_TOL_M = 0.005
"""Lowest sole point within this of z = 0 at the nominal pose; every sole point within 2× of it."""
SCALE_DRIFT_TOL_M = 0.001
"""Stored scale table vs FK-derived link lengths."""


@dataclass
class CheckResult:
    name: str
    ok: bool
    detail: str
    value: float | None = None
    threshold: float | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def check_fk_parity(emb: Embodiment, n: int = 64, seed: int = 0) -> CheckResult:
    qpos = random_configurations(emb, n, seed)
    pts = emb.keypoint_points() + emb.sole_points()
    data = mujoco.MjData(emb.model)
    ref = np.stack([mj_points(emb.model, qp, pts, data) for qp in qpos])
    with torch.no_grad():
        args = [torch.as_tensor(qpos[:, s], dtype=torch.float32) for s in (slice(0, 3), slice(3, 7), slice(7, None))]
        ours = np.concatenate([emb.fk(*args).numpy(), emb.fk.points(*args, "soles").numpy()], axis=1)
    err = float(np.abs(ours - ref).max())
    return CheckResult("fk_parity", err <= FK_PARITY_TOL_M,
                       f"torch FK vs mj_kinematics on {n} random in-limit configurations: max {err * 1e6:.2f} µm",
                       err, FK_PARITY_TOL_M)


def check_distinct(emb: Embodiment) -> CheckResult:
    kp = emb.nominal_keypoints()
    d = np.linalg.norm(kp[:, None] - kp[None], axis=-1) + np.eye(len(kp)) * 1e9
    i, j = np.unravel_index(np.argmin(d), d.shape)
    dmin = float(d[i, j])
    return CheckResult("keypoints_distinct", dmin >= DISTINCT_MIN_M,
                       f"closest pair at the nominal pose: {KEYPOINTS[i]}–{KEYPOINTS[j]} {dmin * 100:.1f} cm",
                       dmin, DISTINCT_MIN_M)


def check_sides(emb: Embodiment) -> CheckResult:
    rep = emb.side_report()
    bad = [p for p, yl, yr in rep if not yl > yr]
    margin = min(yl - yr for _, yl, yr in rep)
    return CheckResult("left_right_sides", not bad,
                       "every left keypoint lies left of its right twin" if not bad
                       else f"left/right swapped for: {', '.join(bad)}", float(margin), 0.0)


def check_nominal_limits(emb: Embodiment) -> CheckResult:
    q = emb.nominal_dof()
    lo, hi = emb.limits.lower, emb.limits.upper
    viol = np.maximum(lo - q, 0) + np.maximum(q - hi, 0)
    worst = int(np.argmax(viol)) if emb.dof else 0
    v = float(viol.max()) if emb.dof else 0.0
    return CheckResult("nominal_within_limits", v <= 1e-9,
                       "nominal pose within joint limits" if v <= 1e-9
                       else f"{emb.joint_names[worst]} outside its limits by {v:.4f}", v, 0.0)


def check_soles(emb: Embodiment) -> CheckResult:
    qp = emb.nominal_qpos()
    z = mj_points(emb.model, qp, emb.sole_points())[:, 2]
    nl, _ = emb.sole_counts
    lowest = float(np.abs(z.min()))
    spread = float(max(z[:nl].max() - z[:nl].min(), z[nl:].max() - z[nl:].min()))
    ok = lowest <= SOLE_GROUND_TOL_M and spread <= 2 * SOLE_GROUND_TOL_M
    return CheckResult("soles_on_ground", ok,
                       f"nominal pose: lowest sole point z = {z.min() * 1000:+.1f} mm, "
                       f"sole flatness {spread * 1000:.1f} mm", lowest, SOLE_GROUND_TOL_M)


def check_scale_table(emb: Embodiment) -> CheckResult:
    derived = emb.derived_scale_table()
    if not emb.spec.scale_table:
        return CheckResult("scale_table", True, "no stored scale table; derived by FK", 0.0, SCALE_DRIFT_TOL_M)
    drift = {k: abs(emb.spec.scale_table[k] - derived[k]) for k in derived}
    worst = max(drift, key=drift.get)
    return CheckResult("scale_table", drift[worst] <= SCALE_DRIFT_TOL_M,
                       f"stored vs FK-derived: worst {worst} {drift[worst] * 1000:.2f} mm", drift[worst],
                       SCALE_DRIFT_TOL_M)


def check_reachability(emb: Embodiment) -> CheckResult:
    """``br-sdk check`` reachability: for 8 random in-limit poses (seed 0; joints at half their random excursion
    from the nominal pose, see :func:`reachability_errors`), IK started at the nominal pose (root placed on the
    targets, up to 300 iterations, seeded restarts) recovers their FK keypoints.
    Statistic: max over the 18 keypoints of the mean error over the poses; passes when ≤ 5 mm."""
    errs = ik.reachability_errors(emb)
    per_kp = errs.mean(axis=0)
    worst = int(np.argmax(per_kp))
    value = float(per_kp[worst])
    return CheckResult("reachability", value <= ik.REACHABILITY_TOL_M,
                       f"IK from the nominal pose recovers FK keypoints of {len(errs)} random in-limit poses: "
                       f"worst keypoint {KEYPOINTS[worst]} {value * 1000:.2f} mm mean (median over all "
                       f"{np.median(errs) * 1000:.2f} mm)", value, ik.REACHABILITY_TOL_M)


CHECKS = (check_fk_parity, check_distinct, check_sides, check_nominal_limits, check_soles, check_scale_table,
          check_reachability)


def run_checks(emb: Embodiment, extra: tuple = ()) -> list[CheckResult]:
    """All checks of ``br-sdk check`` (compiling is implied by having ``emb``)."""
    out = [CheckResult("compiles", True, f"MuJoCo model: {emb.model.nbody - 1} bodies, {emb.dof} DoF")]
    out += [c(emb) for c in (*CHECKS, *extra)]
    return out
