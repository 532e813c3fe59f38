"""The digest of a study: one hash of everything that determines its results.

A results folder records it (``study.json``); a study resumes there only when
its digest is the same (:meth:`studies.store.StudyStore.open`). It is computed
by :func:`study_digest` alone: when a study is loaded (:mod:`studies.sweep`),
and for the first samples of a larger sampling study, to tell whether a folder
holds them (:mod:`studies.extend`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from typing import Any

#: The version of the limits check's rule, in the digest: 2 since a drive's tolerance is of its
#: larger bound magnitude max(|lower|, |upper|) (1: of each bound's own magnitude).
LIMITS_RULE = 2
#: The version of the minmax objective's default scales, in the digest: 2 since a drive is
#: scaled by its bound on its own side (1: by max(|lower|, |upper|) for both signs).
MINMAX_SCALE_RULE = 2
#: The version of a csv trajectory's rates, in the digest of a study with one: 2 since a file
#: with every ``<coordinate>_dot`` and ``_ddot`` column gives q̇ and q̈ (1: always a spline).
CSV_RATES_RULE = 2


def study_digest(
    analyses: Sequence[Mapping[str, Any]],
    cases: Sequence[Mapping[str, Any]],
    inputs: Mapping[str, str],
    version: str,
    series: str | list[str] = "all",
) -> str:
    """16 hex digits of the SHA-256 of what determines a study's results.

    Parameters
    ----------
    analyses : sequence of mapping
        The analyses, each as its ``model_dump()``.
    cases : sequence of mapping
        Every case's configuration mapping (the swept values applied), in case order.
    inputs : mapping
        Each file the cases read (as named in their configuration) → the
        SHA-256 of its content.
    version : str
        The posture-align version that computes the results.
    series : str or list of str
        ``[study] series``: the time series the rows store. The default
        ``"all"`` is left out, so folders written before the key existed keep
        their digest.

    Returns
    -------
    str
        The digest, 16 hex digits.
    """
    digested: dict[str, Any] = {
        "analyses": list(analyses),
        "cases": list(cases),
        "inputs": dict(inputs),
        "version": version,
        # the rule that says "beyond a bound" (studies.limits_check.bound_scale): a folder
        # whose rows were judged by another is not resumed into one table with these
        "limits_rule": LIMITS_RULE,
        # minmax's (and polygon:minmax's) objective: rows of another are not mixed in
        "minmax_scale_rule": MINMAX_SCALE_RULE,
    }
    if any(_trajectory_kind(case) == "csv" for case in cases):
        # a csv motion's rates (dynamics.trajectory_csv): only such studies' digests change
        digested["csv_rates_rule"] = CSV_RATES_RULE
    if series != "all":  # what the rows store; the default leaves the digest as it was
        digested["series"] = series
    text = json.dumps(digested, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _trajectory_kind(case: Mapping[str, Any]) -> Any:
    """The case's ``trajectory.kind`` as written, or None."""
    trajectory = case.get("trajectory")
    return trajectory.get("kind") if isinstance(trajectory, Mapping) else None
