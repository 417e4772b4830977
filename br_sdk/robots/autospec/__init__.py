"""Auto-spec: a checked embodiment spec from any humanoid description (``br-sdk new-robot``).

:func:`propose` analyses the compiled description (tree + geometry, names only as hints; see
:mod:`br_sdk.robots.autospec.analysis`) and returns a :class:`Proposal`; :func:`write_spec` renders it through
``templates/embodiment.yaml.j2`` with a comment on each derived field saying how it was found and how sure the
analysis is. :func:`new_robot` is the whole workflow of ``br-sdk new-robot`` (propose, write, scale table, checks,
register). :func:`render_plugin` makes a pip-installable package that ships embodiments.
"""
from __future__ import annotations

from br_sdk.robots.autospec.analysis import Guess
from br_sdk.robots.autospec.plugin import render_plugin
from br_sdk.robots.autospec.spec import PartialHumanoidError, Proposal, parse_source, propose, write_spec
from br_sdk.robots.autospec.workflow import NewRobot, new_robot

__all__ = ["Guess", "NewRobot", "PartialHumanoidError", "Proposal", "new_robot", "parse_source", "propose",
           "render_plugin", "write_spec"]
