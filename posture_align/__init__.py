"""posture-align: the public Python API.

A thin facade over the library packages (:mod:`dynamics`, :mod:`allocation`,
:mod:`planner`, :mod:`verification`, :mod:`studies`): it re-exports their public
names and holds no logic of its own. Names resolve on first access (PEP 562),
so ``import posture_align`` loads no numerical backend; see ``docs/api.md``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # what a type checker and an IDE see; at run time, __getattr__ below
    from allocation import ALLOCATORS, SampleStatus
    from dynamics import presets
    from dynamics.limits import Limits
    from dynamics.mechanism import (
        Axis,
        Mechanism,
        Platform,
        Positioner,
        Rod,
        replace_axes,
        without_friction,
    )
    from dynamics.newton_euler import InverseDynamicsResult
    from dynamics.trajectory import (
        Trajectory,
        paper_trajectory,
        trajectory_from_expressions,
    )
    from dynamics.trajectory_csv import trajectory_from_csv
    from planner import PLANNERS, PlanProblem, PlanResult
    from posture_align import errors
    from posture_align.api import inverse_dynamics, plan
    from posture_align.errors import ConfigError, InfeasibleError, PostureAlignError, SolverError
    from studies.alignment import Alignment
    from studies.alignment import align_case as align
    from studies.case import Case
    from studies.entry import StudyOutcome, load_case, run_study, simulation_options
    from studies.entry import verify_case as verify
    from studies.log_compare import compare_log
    from studies.malloc_tuning import tune as tune_allocator

    __version__: str

#: Public name → the module that defines it (imported on first access).
_EXPORTS: dict[str, str | tuple[str, str]] = {
    # errors: the one exception root and its children
    "PostureAlignError": "posture_align.errors",
    "ConfigError": "posture_align.errors",
    "InfeasibleError": "posture_align.errors",
    "SolverError": "posture_align.errors",
    # the machine, its motion and limits
    "Mechanism": "dynamics.mechanism",
    "Axis": "dynamics.mechanism",
    "Positioner": "dynamics.mechanism",
    "Platform": "dynamics.mechanism",
    "Rod": "dynamics.mechanism",
    "replace_axes": "dynamics.mechanism",
    "without_friction": "dynamics.mechanism",
    "Limits": "dynamics.limits",
    "Trajectory": "dynamics.trajectory",
    "paper_trajectory": "dynamics.trajectory",
    "trajectory_from_expressions": "dynamics.trajectory",
    "trajectory_from_csv": "dynamics.trajectory_csv",
    "InverseDynamicsResult": "dynamics.newton_euler",
    # allocation and planning
    "ALLOCATORS": "allocation",
    "SampleStatus": "allocation",
    "PLANNERS": "planner",
    "PlanProblem": "planner",
    "PlanResult": "planner",
    # cases, studies, verification
    "Case": "studies.case",
    "load_case": "studies.entry",
    "run_study": "studies.entry",
    "StudyOutcome": "studies.entry",
    "verify": ("studies.entry", "verify_case"),
    "compare_log": "studies.log_compare",
    "simulation_options": "studies.entry",
    "inverse_dynamics": "posture_align.api",
    "plan": "posture_align.api",
    "align": ("studies.alignment", "align_case"),
    "Alignment": "studies.alignment",
    # the process
    "tune_allocator": ("studies.malloc_tuning", "tune"),
}
#: Subpackages and modules exposed as attributes.
_MODULES: dict[str, str] = {"presets": "dynamics.presets", "errors": "posture_align.errors"}

__all__ = [
    "__version__",
    "PostureAlignError",
    "ConfigError",
    "InfeasibleError",
    "SolverError",
    "Mechanism",
    "Axis",
    "Positioner",
    "Platform",
    "Rod",
    "replace_axes",
    "without_friction",
    "Limits",
    "Trajectory",
    "paper_trajectory",
    "trajectory_from_expressions",
    "trajectory_from_csv",
    "InverseDynamicsResult",
    "ALLOCATORS",
    "SampleStatus",
    "PLANNERS",
    "PlanProblem",
    "PlanResult",
    "Case",
    "load_case",
    "run_study",
    "StudyOutcome",
    "verify",
    "compare_log",
    "simulation_options",
    "inverse_dynamics",
    "plan",
    "align",
    "Alignment",
    "tune_allocator",
    "presets",
    "errors",
]


def __getattr__(name: str) -> Any:
    if name == "__version__":
        from posture_align.version import version

        value: Any = version()
    elif name in _MODULES:
        value = importlib.import_module(_MODULES[name])
    elif name in _EXPORTS:
        where = _EXPORTS[name]
        module, attribute = where if isinstance(where, tuple) else (where, name)
        value = getattr(importlib.import_module(module), attribute)
    else:
        raise AttributeError(f"module 'posture_align' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
