"""Notes on values that validate but look like a slip of units: said once per process and field.

A centre of mass typed in millimetres (``com = [100, 50, -50]``) is a valid
vector of metres; the motion is then computed for a platform whose weight acts
a hundred metres away, and the first sign is a limit broken by 100 kN. A
value far outside what the machine's own geometry makes plausible is named
when the case is loaded, with what it is compared with, and the run goes on.
"""

from __future__ import annotations

import logging

import numpy as np

from dynamics.limits import Limits
from dynamics.mechanism import Mechanism

__all__ = [
    "CARRIAGE_MASS_MAX", "COM_REACH", "LAYOUT_REACH", "LIMIT_PLAUSIBLE", "PLATFORM_MASS_MAX",
    "ROD_PLAUSIBLE", "first_time", "forget", "note_case", "note_limits", "note_suspicious",
    "noted",
]

log = logging.getLogger(__name__)
#: A platform centre of mass farther from O_t than this many times the farthest
#: spherical joint is named.
COM_REACH = 10.0
#: A platform (the part and its fixture) or one carriage heavier than this, kg.
PLATFORM_MASS_MAX = 1e5
CARRIAGE_MASS_MAX = 1e4
#: A positioner origin or anchor farther than this from the origin of its frame, m.
LAYOUT_REACH = 100.0
#: Rod values outside (low, high) and the slip each suggests: a steel or aluminium rod
#: of a positioner, E 10 to 1000 GPa, A below 0.1 m² (a 0.3 m square), I below 1e-3 m⁴,
#: free length and guide span below 10 m.
ROD_PLAUSIBLE = {
    "E": (1e10, 1e12, "Pa", "in GPa or MPa? expected Pa"),
    "A": (0.0, 0.1, "m²", "in mm²? expected m²"),
    "I": (0.0, 1e-3, "m⁴", "in mm⁴? expected m⁴"),
    "free_length": (-np.inf, 10.0, "m", "in mm? expected m"),
    "guide_span": (-np.inf, 10.0, "m", "in mm? expected m"),
}
#: Limits beyond what a positioner axis reaches, the slip each suggests: a joint speed
#: above 10 m/s, an acceleration above 100 m/s² (10 g), a drive or an internal-force
#: bound above 1 MN, a stroke bound beyond 100 m.
LIMIT_PLAUSIBLE = {
    "velocity": (10.0, "m/s", "in mm/s? expected m/s"),
    "acceleration": (100.0, "m/s²", "in mm/s²? expected m/s²"),
    "drive": (1e6, "N", "in mN? expected N"),
    "internal_force": (1e6, "N", "in mN? expected N"),
    "stroke": (100.0, "m", "in mm? expected m"),
}
#: The fields already noted in this process (a study's thousand cases, one note), and
#: what was said.
_NOTED: dict[str, str] = {}
#: The INFO lines said since the last :func:`forget` (:func:`first_time`).
_SAID: set[str] = set()


def note_suspicious(mech: Mechanism) -> None:
    """Warn once per field of a value that looks like a slip of units (the module docstring)."""
    reach = max((float(np.linalg.norm(p.anchor)) for p in mech.positioners), default=0.0)
    dist = float(np.linalg.norm(mech.platform.com))
    field = "mechanism.platform.com"
    if reach > 0.0 and dist > COM_REACH * reach:
        _once(
            field,
            "%s = %s m lies %.4g m from O_t, %.3g times as far as the farthest spherical "
            "joint (%.4g m): a value in mm? expected m",
            field,
            "[" + ", ".join(f"{x:g}" for x in mech.platform.com) + "]",
            dist,
            dist / reach,
            reach,
        )
    _note_layout(mech)


def note_limits(limits: Limits, joints: tuple[str, ...], actuators: tuple[str, ...]) -> None:
    """Warn once per kind of limit far beyond a positioner axis (:data:`LIMIT_PLAUSIBLE`)."""
    named = {
        "velocity": (limits.velocity, joints),
        "acceleration": (limits.acceleration, joints),
        "drive": (np.max(np.abs(limits.drive), axis=1), actuators),
        "stroke": (np.max(np.abs(limits.stroke), axis=1), joints),
    }
    for kind, (values, names) in named.items():
        high, unit, slip = LIMIT_PLAUSIBLE[kind]
        big = np.flatnonzero(np.isfinite(values) & (np.asarray(values) > high))
        if big.size:
            k = int(big[0])
            _once(f"limits.{kind}", "limits.%s.%s = %g %s: more than %g %s, beyond what a "
                  "positioner axis reaches: %s", kind, names[k], float(values[k]), unit, high,
                  unit, slip)
    high, unit, slip = LIMIT_PLAUSIBLE["internal_force"]
    if np.isfinite(limits.internal_force) and limits.internal_force > high:
        _once("limits.internal_force", "limits.internal_force = %g %s: more than %g %s: %s",
              limits.internal_force, unit, high, unit, slip)


def note_case(notes: tuple[str, ...]) -> None:
    """Warn once per note of what building a case found (:attr:`studies.case.Case.notes`).

    A study's cases read from one CSV file give the same note: said once,
    and listed in its report with the other load-time notes.
    """
    for note in notes:
        _once(note, "%s", note)


def _once(field: str, text: str, *args: object) -> None:
    """Warn ``text % args`` unless ``field`` was noted before in this process."""
    if field not in _NOTED:
        _NOTED[field] = text % args
        log.warning(text, *args)


def forget() -> None:
    """Forget the notes and lines said so far: a study loaded next says its own again."""
    _NOTED.clear()
    _SAID.clear()


def first_time(line: str) -> bool:
    """Whether ``line`` was not said since the last :func:`forget`; it counts as said now.

    For an INFO line a study's every case would repeat (its machine's
    mobility, the same for 10⁴ masses).
    """
    if line in _SAID:
        return False
    _SAID.add(line)
    return True


def noted() -> list[str]:
    """The notes said in this process so far, in order (a study's report lists them)."""
    return list(_NOTED.values())


def _note_layout(mech: Mechanism) -> None:
    """Masses, rod values and positioner points far outside what such a machine has (units)."""
    if mech.platform.mass > PLATFORM_MASS_MAX:
        _once("platform.mass", "mechanism.platform.mass = %g kg: more than %g t, beyond what "
              "a positioner carries: a value in g? expected kg", mech.platform.mass,
              PLATFORM_MASS_MAX / 1e3)
    for pos in mech.positioners:
        for axis in pos.axes:
            if axis.mass > CARRIAGE_MASS_MAX:
                _once("axis.mass", "mechanism.positioners.%s: the %s axis's mass = %g kg: more "
                      "than %g t for one carriage: a value in g? expected kg", pos.name,
                      axis.direction, axis.mass, CARRIAGE_MASS_MAX / 1e3)
    for pos in mech.positioners:
        base = f"mechanism.positioners.{pos.name}"
        if not any(axis.active for axis in pos.axes):
            _once(f"{base}.axes", "%s.axes: no active axis: positioner %s supports nothing; "
                  "it follows the platform, which carries its carriages' weight, inertia "
                  "and friction (meant? set active = true on one)", base, pos.name)
        for key, (low, high, unit, slip) in ROD_PLAUSIBLE.items():
            value = float(getattr(pos.rod, key))
            if not low <= value <= high:
                _once(f"rod.{key}", "%s.rod.%s = %g %s lies outside %g to %g %s, what a "
                      "positioner's rod has: %s", base, key, value, unit, low, high, unit, slip)
        for key in ("origin", "anchor"):
            point = np.asarray(getattr(pos, key), dtype=float)
            dist = float(np.linalg.norm(point))
            if dist > LAYOUT_REACH:
                _once(f"layout.{key}", "%s.%s = [%s] m lies %.4g m from the origin of its "
                      "frame (more than %g m): a value in mm? expected m", base, key,
                      ", ".join(f"{x:g}" for x in point), dist, LAYOUT_REACH)
