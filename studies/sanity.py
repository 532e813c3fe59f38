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

from dynamics.mechanism import Mechanism

__all__ = ["COM_REACH", "note_suspicious"]

log = logging.getLogger(__name__)
#: A platform centre of mass farther from O_t than this many times the farthest
#: spherical joint is named.
COM_REACH = 10.0
#: The fields already noted in this process (a study's thousand cases, one note).
_NOTED: set[str] = set()


def note_suspicious(mech: Mechanism) -> None:
    """Warn once per field of a value that looks like a slip of units (the module docstring)."""
    reach = max((float(np.linalg.norm(p.anchor)) for p in mech.positioners), default=0.0)
    dist = float(np.linalg.norm(mech.platform.com))
    field = "mechanism.platform.com"
    if reach > 0.0 and dist > COM_REACH * reach and field not in _NOTED:
        _NOTED.add(field)
        log.warning(
            "%s = %s m lies %.4g m from O_t, %.3g times as far as the farthest spherical "
            "joint (%.4g m): a value in mm? expected m",
            field,
            "[" + ", ".join(f"{x:g}" for x in mech.platform.com) + "]",
            dist,
            dist / reach,
            reach,
        )
