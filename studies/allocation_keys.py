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

__all__ = ["allocation_keys", "method_and_rule"]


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


def method_and_rule(spelled: str, field: str) -> tuple[str, str | None]:
    """``"polygon:center"`` → ``("polygon", "center")``; ``"dc"`` → ``("dc", None)``, checked.

    The spelling every command and study accepts for a method with its
    polygon rule.

    Parameters
    ----------
    spelled : str
        A method name, ``polygon`` with a ``:rule`` suffix allowed.
    field : str
        What to name in an error (``--method``, ``--methods``).

    Raises
    ------
    ConfigError
        For an unknown method (listing the known ones), a rule on a method
        other than polygon, or an unknown rule (listing the rules).
    """
    from allocation import check_method
    from posture_align.errors import ConfigError
    from studies.config import POLYGON_RULES

    method, colon, rule = spelled.partition(":")
    try:
        check_method(method)  # the strategy's backend is not imported here
    except ConfigError as exc:
        raise ConfigError(f"{field}: {str(exc).removeprefix('allocation.method: ')}") from None
    if not colon:
        return method, None
    if method != "polygon":
        raise ConfigError(f"{field}: {spelled!r}: only polygon takes a ':rule' suffix")
    if rule not in POLYGON_RULES:
        raise ConfigError(
            f"{field}: {spelled!r}: unknown polygon rule {rule!r}; expected one of "
            f"{', '.join(POLYGON_RULES)}"
        )
    return method, rule
