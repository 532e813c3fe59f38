"""The installed version of posture-align: a bottom module, like :mod:`posture_align.errors`.

Every output that records what produced it (the study fingerprint, the report,
``--version``) asks here, so they cannot disagree.
"""

from __future__ import annotations

from functools import cache

__all__ = ["version"]


@cache
def version() -> str:
    """The installed distribution's version, or ``"0+unknown"`` in a tree never installed."""
    from importlib import metadata

    try:
        return metadata.version("posture-align")
    except metadata.PackageNotFoundError:
        return "0+unknown"
