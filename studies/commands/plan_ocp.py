"""Transitional: the optimal control is no longer a branch of the ``plan`` command.

``posture-align plan`` plans either method through :mod:`studies.planning`;
this module only keeps the old name of the problem builder for callers not yet
moved to :func:`studies.planning.build_plan_problem` (``studies.sweep``). It
defines nothing and imports nothing of :mod:`studies.commands`; remove it when
no module imports it.
"""

from __future__ import annotations

from studies.planning import build_plan_problem as ocp_problem

__all__ = ["ocp_problem"]
