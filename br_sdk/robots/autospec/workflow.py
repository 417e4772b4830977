"""The new-robot workflow (``br-sdk new-robot``): a description in, a written, scaled, checked and optionally
registered spec out — :func:`new_robot`."""
from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from br_sdk.core.io import atomic_write_text
from br_sdk.robots import registry
from br_sdk.robots.assets import trusting_code
from br_sdk.robots.autospec.spec import Proposal, propose, write_spec
from br_sdk.robots.embodiment import Embodiment, load_embodiment
from br_sdk.robots.spec import with_scale_table_text


class Check(Protocol):
    """One check's result (:class:`br_sdk.evaluation.robot_checks.CheckResult` is one)."""

    name: str
    ok: bool
    detail: str

    def to_dict(self) -> dict: ...


@dataclass
class NewRobot:
    """What :func:`new_robot` did: the ``proposal``, the ``spec`` file written, the loaded ``embodiment``, the
    ``checks`` and their verdict ``ok``, the ``registered_spec`` (None unless registered) and the warnings given."""

    proposal: Proposal
    spec: Path
    embodiment: Embodiment
    checks: list[Check]
    registered_spec: str | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.checks)

    def to_dict(self) -> dict[str, Any]:
        """The JSON document of ``br-sdk new-robot --json``: ok, spec, dof, the proposal's fields (guesses, the
        review list, ...), checks, registered (and registered_spec), warnings."""
        doc = {"ok": self.ok, "spec": str(self.spec), "dof": self.embodiment.dof, **self.proposal.to_dict(),
               "checks": [r.to_dict() for r in self.checks], "registered": self.registered_spec is not None,
               "warnings": self.warnings}
        if self.registered_spec is not None:
            doc["registered_spec"] = self.registered_spec
        return doc


def new_robot(source: str | Path, name: str, checks: Callable[[Embodiment], Sequence[Check]], *,
              out: str | Path | None = None, display_name: str | None = None, register: bool = False,
              overwrite: bool = False, trust: bool = False) -> NewRobot:
    """Propose a spec from ``source`` (:func:`~br_sdk.robots.autospec.propose`), write it to
    ``out/embodiment.yaml`` (default ``./<name>``) with its FK-derived scale table, load it and run ``checks`` on it.

    Args:
        source: a ``.urdf``, ``.xml`` (MJCF) or ``.xacro`` file, or ``package:DIST:PATH``.
        name: the robot's snake_case id; ``display_name``: its human-readable name (default from ``name``).
        checks: the checks to run on the loaded robot (``br_sdk.evaluation.robot_checks.run_checks``: a stage above
            this one, so the caller passes it).
        register: register the spec in the user registry when every check passes (``overwrite``: replacing a robot
            of the same name).
        trust: xacro is code: expand it with its ``$(eval ...)``, builtins and includes anywhere.

    Returns:
        :class:`NewRobot`; its ``warnings`` are the messages of the warnings given on the way (each once, sorted).
    """
    out = Path(out) if out is not None else Path.cwd() / name
    with warnings.catch_warnings(record=True) as caught, trusting_code(trust):
        warnings.simplefilter("always")
        prop = propose(source, name, display_name=display_name)
        path = write_spec(prop, out)
        emb = load_embodiment(path, trust=trust)
        atomic_write_text(path, with_scale_table_text(path.read_text(), emb.derived_scale_table()))
        emb = load_embodiment(path, trust=trust)
        results = list(checks(emb))
    done = NewRobot(prop, path, emb, results, warnings=sorted({str(w.message) for w in caught}))
    if done.ok and register:
        done.registered_spec = registry.register_robot(path, overwrite=overwrite, trust=trust).spec_file
    return done
