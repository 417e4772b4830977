"""What the per-robot benchmarks share: the mocap motions beside the checkout and the method names they take.

A method is ``ik`` or ``decoder``, optionally with ``+refine`` and ``+balance`` (refinement and its balance step),
``+noplant`` (the planted-feet stage, on by default, off), ``+physics`` (the dynamics stage last) and, for the decoder,
``+full`` or ``+distilled`` (which of the robot's decoders; default: the CPU's pick), e.g. ``decoder+refine`` or
``ik+noplant``; ``+level`` is accepted for older scripts and does nothing.
"""
from __future__ import annotations

from pathlib import Path

SHARED_BVH = Path(__file__).resolve().parents[2] / "shared" / "motions" / "bvh"
"""The default ``--bvh`` folder: ``../shared/motions/bvh`` beside the checkout."""


def bvh_motions(folder: Path) -> dict:
    """``{file stem: HumanMotion}`` of every ``.bvh`` in ``folder`` (sorted; none when the folder is absent)."""
    import br_sdk

    return {f.stem: br_sdk.load_motion(f) for f in sorted(folder.glob("*.bvh"))} if folder.is_dir() else {}


def method_options(method: str, **kw) -> object:
    """The :class:`br_sdk.retargeting.pipeline.RetargetOptions` of a method name (module docstring), with ``kw``."""
    from br_sdk.retargeting.pipeline import RetargetOptions

    parts = method.split("+")
    unknown = set(parts[1:]) - {"refine", "balance", "noplant", "physics", "level", "full", "distilled"}
    if unknown:
        raise SystemExit(f"unknown method part(s) {sorted(unknown)} in {method!r} "
                         "(refine, balance, noplant, physics, full, distilled)")
    variant = "full" if "full" in parts else "distilled" if "distilled" in parts else "auto"
    if "physics" in parts:
        import br_sdk.physics.trajopt  # noqa: F401  (registers the dynamics stage, as br_sdk.retarget does)
    return RetargetOptions(method=parts[0], refine="refine" in parts, balance="balance" in parts, variant=variant,
                           plant_feet="noplant" not in parts, physics="physics" in parts, **kw)


def run_and_execute(retargeter, emb, motion) -> tuple:
    """``(robot motion, feasibility summary, execute_clips result)`` of one human motion by one
    :class:`~br_sdk.retargeting.pipeline.Retargeter` (what bench_exec and bench_walkgen measure per motion)."""
    from br_sdk.physics.feasibility import feasibility
    from br_sdk.physics.tracker import execute_clips

    rm, _ = retargeter.run(motion)
    return rm, feasibility(rm, emb).summary(), execute_clips(rm, emb)
