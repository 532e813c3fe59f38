"""Which ``[allocation]`` keys of a case go to an allocation method: one rule for every caller.

A key set in ``[allocation]`` belongs to the case's own method (``[allocation]
method``): for that method every key set goes on, read or not, so that a key
it does not read is refused by name (``allocation.<key>: not an option of
...``). Another method (the command line's ``--method``, a comparison, a
study's row) gets only the keys it reads. :func:`studies.case.allocation_options`
builds a run's options with this rule, and :func:`studies.analyses.row_config`
writes a study row's configuration with it, so that the row's file reruns the
row exactly as the study ran it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["allocation_keys"]


def allocation_keys(allocation: Mapping[str, Any], method: str) -> dict[str, Any]:
    """The ``[allocation]`` keys (without ``method``) that go to ``method``, with their values.

    Parameters
    ----------
    allocation : mapping
        The case's ``[allocation]`` table (``method`` and the keys set); a key
        whose value is None counts as not set.
    method : str
        The allocation method that runs (its name, without a ``:rule``).

    Returns
    -------
    dict
        Every key set when ``method`` is the table's own ``method``; otherwise
        only those in ``allocation.OPTIONS[method]`` (none for an unknown
        method, which its lookup refuses by name).
    """
    from allocation import OPTIONS

    given = {k: v for k, v in allocation.items() if k != "method" and v is not None}
    if method == allocation.get("method"):
        return given
    reads = OPTIONS.get(method, ())
    return {k: v for k, v in given.items() if k in reads}
