"""Notes on the values of a written-out layout that the override tables replace.

``[mechanism.rods]`` (every rod), ``[mechanism.rods.<name>]`` (one rod) and
``[mechanism.masses]`` (one joint) apply on top of the machine, a preset's or
a layout's, and win over what its positioners state themselves — as they
do for a preset, and as a study sweeping them needs. A layout that also gives
the same value in its ``[[mechanism.positioners]]`` entry has it replaced:
said once per process and field (a study's thousand cases, one note), so a
value written in two places is never silently one of them.
"""

from __future__ import annotations

import logging
from typing import Any

__all__ = ["note_replaced", "replaced_layout_values"]

log = logging.getLogger(__name__)
#: The (override field, layout field) pairs already noted in this process.
_NOTED: set[tuple[str, str]] = set()


def replaced_layout_values(cfg: Any) -> list[tuple[str, str, Any, Any]]:
    """Each layout value an override table replaces: (override field, layout field, old, new).

    Parameters
    ----------
    cfg : MechanismConfig
        The validated ``[mechanism]`` table; nothing when it has no
        ``positioners`` of its own.
    """
    if cfg.positioners is None:
        return []
    out = []
    every = {k: v for k, v in cfg.rods.model_dump().items() if k != "per_rod" and v is not None}
    for i, pos in enumerate(cfg.positioners):
        own = {k: v for k, v in pos.rod.model_dump().items() if v is not None}
        one = cfg.rods.per_rod.get(pos.name)
        mine = {} if one is None else {k: v for k, v in one.model_dump().items() if v is not None}
        for key, value in own.items():
            if key in mine:
                field, new = f"mechanism.rods.{pos.name}.{key}", mine[key]
            elif key in every:
                field, new = f"mechanism.rods.{key}", every[key]
            else:
                continue
            if new != value:
                out.append((field, f"mechanism.positioners[{i}].rod.{key}", value, new))
        for k, axis in enumerate(pos.axes):
            joint = pos.name + axis.direction
            if joint in cfg.masses and cfg.masses[joint] != axis.mass:
                out.append(
                    (
                        f"mechanism.masses.{joint}",
                        f"mechanism.positioners[{i}].axes[{k}].mass",
                        axis.mass,
                        cfg.masses[joint],
                    )
                )
    return out


def note_replaced(cfg: Any) -> None:
    """Log a warning for each layout value an override replaces, once per process and field."""
    for field, layout, old, new in replaced_layout_values(cfg):
        if (field, layout) in _NOTED:
            continue
        _NOTED.add((field, layout))
        log.warning(
            "%s = %g replaces %s = %g: the override tables win over the layout's own values "
            "(set the value in one place)",
            field,
            new,
            layout,
            old,
        )
