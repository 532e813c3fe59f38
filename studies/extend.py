"""Extending a sampling study in its results folder: more samples, the finished ones kept.

A folder holds one study (its digest in ``study.json``, which covers every
case). A sampling study run again with a larger ``samples`` is a different
study, yet its first samples may be exactly the cases the folder holds: then
the folder is recorded as the larger study and only the new cases are
computed (the ordinary resume). This is accepted only when it is provable:

* the folder records its sampling (``mode``, ``seed``, ``samples``: written
  by :func:`studies.entry.run_study`) for a study of the same name, with the
  same mode and seed and fewer samples, k;
* the mode draws the same first k samples whatever the total: ``random``
  (each path its own stream) and ``sobol`` (a scrambled Sobol' sequence: its
  first 2^j points are those of 2^j drawn alone), not ``lhs``, whose strata
  depend on the number of samples;
* the new study's first k samples keep their case ids (a grid combined with
  the samples shifts them: a case's index counts the samples of the grid
  points before it);
* their digest (:func:`studies.study_digest.study_digest`, as a loaded
  study's) is the one the folder records, and every case its ledger holds is
  one of them.

``study.json`` is then rewritten atomically, with the new digest, case count
and sampling and the old ones in ``extended``: killed right after, the folder
resumes as the larger study.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from posture_align.errors import ConfigError
from studies import standard_json
from studies.batch import COMPILED_STUDY_CASES, kernels_from
from studies.ledger import Ledger
from studies.output import atomic_write_text
from studies.sampling import effective_samples
from studies.store import StudyStore
from studies.study_digest import study_digest
from studies.sweep import CaseSpec, Study
from studies.wording import count, verb

log = logging.getLogger(__name__)

__all__ = ["extend_folder", "first_samples"]

#: What a refusal advises.
ADVICE = "run the study into a new --out, or remove the folder to compute it afresh"


def first_samples(study: Study, k: int) -> list[CaseSpec]:
    """The cases of ``study`` whose draw index (``sample``) is below ``k``, in case order."""
    return [c for c in study.cases if int(c.values.get("sample", 0)) < k]


def extend_folder(root: Path, study: Study, sampling: dict[str, Any]) -> int | None:
    """Record ``root`` as ``study`` when it holds the study's first samples; else leave it.

    Nothing is done (``None``) when the folder holds no ``study.json``, holds
    this same study, or cannot be an extension of it (another name or mode or
    seed, as many samples or more, no sampling recorded, or an unreadable
    manifest): :meth:`studies.store.StudyStore.open` then resumes or refuses it
    as before.

    Parameters
    ----------
    root : Path
        The results folder (``--out``).
    study : Study
        The loaded study.
    sampling : dict
        Its sampling settings as ``study.json`` records them (``mode``,
        ``seed``, ``samples`` as written).

    A folder extended from this very study (its digest in ``extended``) is
    recorded as this study again when no case beyond it has run
    (:func:`_back_to_earlier`), and ``None`` is returned.

    Returns
    -------
    int or None
        The number of samples the folder held (k), when it was extended.

    Raises
    ------
    ConfigError
        For a study of the same name, mode and seed with more samples that
        cannot extend the folder: mode ``lhs``; a grid combined with the
        samples (the case ids shift); first samples computed from other input
        files, by another version or storing other series (named, as
        :meth:`studies.store.StudyStore.mismatch` does), or otherwise not
        those the folder holds (a distribution, the base case or an analysis
        changed); cases in its ledger that are not among them. For this
        study on a folder extended from it once cases beyond it have run.
        Or when another run is writing to the folder.
    """
    manifest = Path(root) / "study.json"
    old = _read(manifest)
    plan = study.sampling
    if old is None or old.get("digest") == study.digest or plan is None:
        return None
    if _earlier(old, study.digest) is not None:
        _back_to_earlier(root, study, sampling)
        return None
    was = old.get("sampling")
    if not isinstance(was, dict) or old.get("name") != study.name:
        return None
    recorded = was.get("samples")
    if (
        was.get("mode") != plan.mode
        or was.get("seed") != plan.seed
        or not isinstance(recorded, int)
        or isinstance(recorded, bool)
        or recorded < 1
    ):
        return None
    k, _ = effective_samples(plan.mode, recorded)
    n = plan.samples
    if k >= n:
        return None  # fewer samples (or as many, something else changed): a different study
    where = f"{root}: holds {k} samples of study {study.name!r}"
    if plan.mode == "lhs":
        raise ConfigError(
            f"{where}; this run asks for {n}: a study in mode 'lhs' cannot be extended, a "
            f"Latin hypercube's strata depend on the number of samples, so its first {k} "
            f"of {n} samples are not the {k} computed. Run the {n} samples into a new --out, "
            "or use mode 'random' or 'sobol', whose first samples stay the same when more "
            "are drawn"
        )
    prefix = first_samples(study, k)
    kept = [f"case-{i:04d}-{c.case_id.rsplit('-', 1)[-1]}" for i, c in enumerate(prefix)]
    if kept != [c.case_id for c in prefix]:
        raise ConfigError(
            f"{where}; this run asks for {n}: grid keys combined with sampling cannot be "
            "extended, the case ids of the finished samples (their index counts the samples "
            f"of the grid points before them) would change; {ADVICE}"
        )
    inputs = {name: study.inputs[name] for c in prefix for name in c.inputs}
    dumped = [a.model_dump() for a in study.analyses]
    digest = study_digest(dumped, [c.data for c in prefix], inputs, study.version, study.series)
    if digest != old.get("digest"):
        if (
            old.get("inputs") != inputs
            or old.get("version") != study.version
            or old.get("series", "all") != study.series
        ):  # named over the first samples' own inputs, not files only the new ones read
            raise ConfigError(
                StudyStore(root).mismatch(old, study.name, inputs, study.version, study.series)
            )
        raise ConfigError(
            f"{where}; this run asks for {n}, but its first {k} samples are not those in "
            f"the folder (a distribution, the base case or an analysis changed); {ADVICE}"
        )
    ledger = Ledger(root)
    ledger.acquire()
    try:
        if _read(manifest) != old:
            return None  # another run changed it meanwhile: StudyStore.open judges it afresh
        state = ledger.load()
        foreign = sorted((set(state.rows) | state.done) - {c.case_id for c in prefix})
        if foreign:
            raise ConfigError(
                f"{where}, but also {count(len(foreign), 'case')} that "
                f"{verb(len(foreign), 'is', 'are')} not among them "
                f"({foreign[0]}, …); {ADVICE}"
            )
        history = old.get("extended")
        _record(
            manifest,
            old,
            study,
            sampling,
            [
                *(history if isinstance(history, list) else []),
                {"samples": recorded, "drawn": k, "digest": old.get("digest")},
            ],
        )
    finally:
        ledger.release()
    log.warning(
        "extending study %s from %d to %d samples: the %d finished samples are kept",
        study.name,
        k,
        n,
        sum(1 for c in prefix if c.case_id in state.done),
    )
    if kernels_from(len(prefix)) != kernels_from(len(study.cases)):
        log.warning(
            "study %s: its first %d cases ran on the numpy path, the new ones run on the "
            "compiled kernels (a study of %d cases or more): the two agree to round-off, "
            "not bit for bit",
            study.name,
            len(prefix),
            COMPILED_STUDY_CASES,
        )
    return k


def _earlier(old: dict[str, Any], digest: str) -> int | None:
    """The index in ``old``'s ``extended`` history of the study with ``digest``, if any."""
    history = old.get("extended")
    for i, entry in enumerate(history if isinstance(history, list) else []):
        if isinstance(entry, dict) and entry.get("digest") == digest:
            return i
    return None


def _back_to_earlier(root: Path, study: Study, sampling: dict[str, Any]) -> None:
    """The folder was extended from ``study``: make it ``study`` again if nothing beyond it ran.

    An extension recorded but never computed (the run stopped before its
    first new case: a scheduler that did not answer, a Ctrl-C) leaves the
    folder holding exactly ``study``'s cases: it is recorded as ``study``
    again and resumes. Once a case beyond ``study``'s is finished, the folder
    is the larger study's and this is refused, saying so.

    Raises
    ------
    ConfigError
        When the folder holds cases that are not ``study``'s.
    """
    manifest = Path(root) / "study.json"
    ledger = Ledger(root)
    ledger.acquire()
    try:
        current = _read(manifest)
        index = None if current is None else _earlier(current, study.digest)
        if current is None or index is None:
            return  # changed meanwhile: StudyStore.open judges it afresh
        state = ledger.load()
        ids = {c.case_id for c in study.cases}
        beyond = sorted((set(state.rows) | state.done) - ids)
        cases = current.get("cases")
        if beyond:
            held = current.get("sampling")
            samples = held.get("samples") if isinstance(held, dict) else None
            raise ConfigError(
                f"{root}: holds study {study.name!r} extended to {cases} cases "
                f"(samples = {samples}), {len(beyond)} of them computed (or to be computed "
                f"again) beyond the {len(ids)} of this run ({beyond[0]}, …): run the study "
                "with more samples to go on, or choose another --out"
            )
        _record(manifest, current, study, sampling, current["extended"][:index])
    finally:
        ledger.release()
    log.warning(
        "study %s: the folder was extended to %s cases but none beyond this run's %d was "
        "computed; it holds this study again",
        study.name,
        cases,
        len(study.cases),
    )


def _record(
    manifest: Path,
    old: dict[str, Any],
    study: Study,
    sampling: dict[str, Any],
    history: list[dict[str, Any]],
) -> None:
    """Rewrite ``study.json`` (atomically) as ``study``'s, with ``history`` as ``extended``.

    Raises
    ------
    ConfigError
        When the file cannot be written.
    """
    record = {
        **old,
        "digest": study.digest,
        "cases": len(study.cases),
        "inputs": study.inputs,
        "version": study.version,
        "sampling": sampling,
        "study_file": json.loads(standard_json.dumps(study.source, default=str)),
        "extended": history,
    }
    if not history:
        del record["extended"]
    try:
        atomic_write_text(manifest, standard_json.dumps(record, indent=2) + "\n")
    except OSError as exc:
        raise ConfigError(f"{manifest}: cannot record the study: {exc.strerror or exc}") from None


def _read(manifest: Path) -> dict[str, Any] | None:
    """The folder's ``study.json``; None when there is none, or it is unreadable (said later)."""
    try:
        old = standard_json.loads(manifest.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return old if isinstance(old, dict) else None
