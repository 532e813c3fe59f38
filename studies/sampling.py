"""Sampling sweeps: Monte-Carlo and quasi-Monte-Carlo cases drawn from per-path distributions.

A ``[sweep]`` in mode ``random``, ``sobol`` or ``lhs`` maps dotted paths to
distributions (``{ normal = [561.0, 20.0] }``) and draws ``samples`` values of
every one. Every draw starts as a point of the unit hypercube — independent
uniforms (``random``, numpy's PCG64), a scrambled Sobol' sequence (``sobol``)
or a Latin hypercube (``lhs``, :mod:`scipy.stats.qmc`) — mapped through each
distribution's inverse CDF (``scipy.stats`` ``ppf``). A vector distribution
(its parameters lists, element-wise) takes one dimension per element; a
``choice`` takes one. The draws depend only on the seed and the sweep itself,
never on the order or the number of workers that compute the cases, so a study
loaded again — to resume it — has the same cases, the same values and the same
case ids.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from posture_align.errors import ConfigError
from studies.config_file import MAX_ECHO, echo
from studies.sweep_paths import SWEEP_SETTINGS, setting_typo

log = logging.getLogger(__name__)

#: The sweep modes that draw samples.
SAMPLING_MODES = ("random", "sobol", "lhs")
#: Default ``[sweep] seed``: a study without one is still reproducible.
DEFAULT_SEED = 0
#: Each continuous distribution's parameters, in the order they are written.
PARAMETERS: dict[str, tuple[str, ...]] = {
    "normal": ("mean", "sd"),
    "uniform": ("low", "high"),
    "truncnormal": ("mean", "sd", "low", "high"),
    "triangular": ("low", "mode", "high"),
    "lognormal": ("mu", "sigma"),
}
#: Every distribution a sweep path may name.
DISTRIBUTIONS = (*PARAMETERS, "choice")
#: The grid modes (values listed, not drawn).
GRID_MODES = ("grid", "zip")
#: Unit-cube coordinates are kept this far from 0 and 1 (an inverse CDF is infinite there).
_EDGE = 2.0**-53


def _short(path: str) -> str:
    return path if len(path) <= MAX_ECHO else f"{path[:MAX_ECHO]}…"


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class Distribution:
    """One sampled input: a dotted path and its distribution.

    Attributes
    ----------
    path : str
        The dotted config path the draws are written to.
    kind : str
        One of :data:`DISTRIBUTIONS`.
    params : ndarray, shape (n_params, width)
        The continuous distribution's parameters (:data:`PARAMETERS`), one
        column per element; empty for ``choice``.
    vector : bool
        Whether a draw is a list of ``width`` numbers (else one number).
    choices : list
        The values of a ``choice`` (any case-file values).
    weights : ndarray, shape (len(choices),)
        Their probabilities (summing to 1).
    spec : dict
        The distribution as written (for the report).
    """

    path: str
    kind: str
    params: NDArray[np.float64]
    vector: bool
    choices: list[Any]
    weights: NDArray[np.float64]
    spec: dict[str, Any]

    @property
    def dims(self) -> int:
        """Unit-cube dimensions one draw takes: one per element, one for a choice."""
        return 1 if self.kind == "choice" else int(self.params.shape[1])

    def ppf(self, u: NDArray[np.float64]) -> list[Any]:
        """Map unit-cube points to values: the inverse CDF, element-wise.

        Parameters
        ----------
        u : ndarray, shape (n, dims)
            Points in (0, 1).

        Returns
        -------
        list
            n values: numbers, lists of numbers (a vector) or choices.
        """
        if self.kind == "choice":
            edges = np.cumsum(self.weights)
            index = np.minimum(np.searchsorted(edges, u[:, 0], side="right"), len(edges) - 1)
            return [self.choices[int(k)] for k in index]
        x = self._continuous(u)
        return (
            [[float(v) for v in row] for row in x] if self.vector else [float(v) for v in x[:, 0]]
        )

    def _continuous(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        from scipy import stats

        p = self.params
        if self.kind == "normal":
            return np.asarray(stats.norm.ppf(u, loc=p[0], scale=p[1]), float)
        if self.kind == "uniform":
            return np.asarray(stats.uniform.ppf(u, loc=p[0], scale=p[1] - p[0]), float)
        if self.kind == "truncnormal":
            a, b = (p[2] - p[0]) / p[1], (p[3] - p[0]) / p[1]
            x = np.asarray(stats.truncnorm.ppf(u, a, b, loc=p[0], scale=p[1]), float)
            return np.clip(x, p[2], p[3])  # the ppf's round-off never leaves [low, high]
        if self.kind == "triangular":
            c = (p[1] - p[0]) / (p[2] - p[0])
            return np.asarray(stats.triang.ppf(u, c, loc=p[0], scale=p[2] - p[0]), float)
        return np.asarray(stats.lognorm.ppf(u, p[1], scale=np.exp(p[0])), float)

    def describe(self) -> str:
        """The distribution as the report shows it: ``normal(mean=561, sd=20)``."""
        if self.kind == "choice":
            return f"choice of {len(self.choices)}"
        names = PARAMETERS[self.kind]
        vals = [self.params[k] for k in range(len(names))]
        text = ", ".join(
            f"{n}={_compact(v) if self.vector else f'{v[0]:.6g}'}"
            for n, v in zip(names, vals, strict=True)
        )
        return f"{self.kind}({text})"


def _compact(v: NDArray[np.float64]) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"


def is_distribution(value: Any) -> bool:
    """Whether a ``[sweep]`` value is a distribution table (else a list of values)."""
    return isinstance(value, dict)


def parse_distribution(path: str, spec: dict[str, Any]) -> Distribution:
    """Validate one distribution table of ``[sweep]``.

    Raises
    ------
    ConfigError
        ``sweep.<path>: ...`` naming the distribution, the value and what was
        expected: an unknown or missing distribution (a near miss, ``normel``
        or ``Uniform``, with the name it is close to), a wrong number of
        parameters, lists of unequal length, sd <= 0, low >= high (a vector
        naming the elements), ...
    """
    where = f"sweep.{_short(path)}"
    kinds = [k for k in spec if k in DISTRIBUTIONS]
    unknown = [k for k in spec if k not in DISTRIBUTIONS and k != "weights"]
    if unknown or len(kinds) != 1:
        hint = next((h for h in map(_near_distribution, unknown) if h), "")
        raise ConfigError(
            f"{where}: expected one distribution ({', '.join(DISTRIBUTIONS)}; 'weights' "
            f"with choice), got {echo(spec)}{hint}"
        )
    kind = kinds[0]
    if "weights" in spec and kind != "choice":
        raise ConfigError(f"{where}: 'weights' goes with choice only, got {echo(spec)}")
    if kind == "choice":
        return _parse_choice(path, where, spec)
    raw = spec[kind]
    names = PARAMETERS[kind]
    if not isinstance(raw, list) or len(raw) != len(names):
        raise ConfigError(
            f"{where}: {kind} expects [{', '.join(names)}] (each a number, or a list of "
            f"numbers element-wise), got {echo(raw)}"
        )
    widths = {len(p) for p in raw if isinstance(p, list)}
    ok = all(
        _is_number(p) or (isinstance(p, list) and p and all(_is_number(x) for x in p)) for p in raw
    )
    if not ok or len(widths) > 1:
        raise ConfigError(
            f"{where}: {kind} parameters [{', '.join(names)}] must be finite numbers, or "
            f"lists of finite numbers of one length (one per element), got {echo(raw)}"
        )
    vector = bool(widths)
    width = widths.pop() if widths else 1
    params = np.array(
        [[float(x) for x in p] if isinstance(p, list) else [float(p)] * width for p in raw]
    )
    _check_parameters(where, kind, params, raw)
    return Distribution(path, kind, params, vector, [], np.zeros(0), dict(spec))


def _near_distribution(key: Any) -> str:
    """``"; did you mean 'normal'?"`` for a near miss of a distribution's name, or ``""``.

    The name is compared in lower case: ``Uniform`` is told ``uniform``.
    """
    known = [*DISTRIBUTIONS, "weights"]
    near = difflib.get_close_matches(str(key)[:MAX_ECHO].lower(), known, n=1, cutoff=0.6)
    return f"; did you mean {near[0]!r}?" if near else ""


def _says(template: str, *columns: NDArray[np.float64]) -> Callable[[int], str]:
    """How element k breaks a rule: ``template`` filled with each column's value there."""
    return lambda k: template.format(*(f"{c[k]:g}" for c in columns))


#: Elements of a vector distribution named in one message (the rest counted).
MAX_ELEMENTS = 3


def _check_parameters(where: str, kind: str, p: NDArray[np.float64], raw: Any) -> None:
    """The parameter relations of each distribution, element-wise.

    Every relation that fails is said in one message; for a vector, the
    elements that break it with their values (``element 0: low 0.1 >= high
    -0.1``), unless the parameters involved are single numbers for all.
    """
    names = PARAMETERS[kind]
    col = {n: p[k] for k, n in enumerate(names)}
    listed = {n for n, r in zip(names, raw, strict=True) if isinstance(r, list)}
    # (relation, the parameters it involves, which elements break it, how each breaks it)
    rules: list[tuple[str, tuple[str, ...], NDArray[np.bool_], Callable[[int], str]]] = []
    for sd in ("sd", "sigma"):
        if sd in col:
            rule = "sd > 0" if sd == "sd" else "sigma > 0 (the sd of log x)"
            rules.append((rule, (sd,), ~(col[sd] > 0), _says(f"{sd} {{}} <= 0", col[sd])))
    reversed_ = np.zeros(p.shape[1], bool)
    if "low" in col:
        low, high = col["low"], col["high"]
        reversed_ = ~(low < high)
        says = _says("low {} >= high {}", low, high)
        rules.append(("low < high", ("low", "high"), reversed_, says))
    if kind == "triangular":  # an element with low >= high is said once, by the rule above
        mode = col["mode"]
        outside = ~((low <= mode) & (mode <= high)) & ~reversed_
        says = _says("mode {} outside [{}, {}]", mode, low, high)
        rules.append(("low <= mode <= high", names, outside, says))
    broken = [(rule, used, bad, say) for rule, used, bad, say in rules if bad.any()]
    if broken:
        details = [
            f"element {k}: {say(k)}"
            for _, used, bad, say in broken
            if listed & set(used)
            for k in map(int, np.flatnonzero(bad))
        ]
        if len(details) > MAX_ELEMENTS:
            more = len(details) - MAX_ELEMENTS
            details = [*details[:MAX_ELEMENTS], f"{more} more"]
        which = f" ({'; '.join(details)})" if details else ""
        raise ConfigError(
            f"{where}: {kind} [{', '.join(names)}] needs "
            f"{' and '.join(b[0] for b in broken)}{which}, got {kind} = {echo(raw)}"
        )
    if kind == "lognormal":
        # mu is the log of the median: a median written in its place draws exp(2e11) = inf
        top = p[0] + 10.0 * np.abs(p[1])
        if not np.all(top < np.log(np.finfo(float).max)):
            k = int(np.argmax(~(top < np.log(np.finfo(float).max))))
            raise ConfigError(
                f"{where}: lognormal [mu, sigma] takes mu = log of the median, and its "
                f"draws reach exp(mu + 10 sigma) = exp({top[k]:g}), beyond the float range, "
                f"got lognormal = {echo(raw)}; for a median "
                f"of {p[0][k]:g} give mu = ln({p[0][k]:g}) = {np.log(abs(p[0][k]) or 1.0):.6g}"
            )


def _parse_choice(path: str, where: str, spec: dict[str, Any]) -> Distribution:
    choices = spec["choice"]
    if not isinstance(choices, list) or not choices:
        raise ConfigError(
            f"{where}: choice expects a non-empty list of values, got {echo(choices)}"
        )
    weights = spec.get("weights")
    if weights is None:
        w = np.full(len(choices), 1.0 / len(choices))
    else:
        if (
            not isinstance(weights, list)
            or len(weights) != len(choices)
            or not all(_is_number(x) and x >= 0 for x in weights)
            or not sum(weights) > 0
        ):
            raise ConfigError(
                f"{where}: weights expects {len(choices)} numbers >= 0 (one per choice, not "
                f"all 0), got {echo(weights)}"
            )
        w = np.asarray(weights, float) / float(sum(weights))
    return Distribution(path, "choice", np.zeros((0, 1)), False, list(choices), w, dict(spec))


def effective_samples(mode: str, samples: int) -> tuple[int, str | None]:
    """The number of samples drawn, and a note when it differs from the one asked for.

    A Sobol' sequence is balanced only at powers of two: ``sobol`` rounds
    ``samples`` up to the next one (and says so).
    """
    if mode != "sobol" or samples & (samples - 1) == 0:
        return samples, None
    n = 1 << (samples - 1).bit_length()
    return n, (
        f"sweep.samples = {samples}: mode 'sobol' is balanced only at a power of 2; "
        f"drawing {n} samples (write samples = {n // 2} or {n} to choose)"
    )


def path_key(path: str) -> int:
    """A stable 64-bit key of a dotted path (its own random stream in mode ``random``)."""
    return int.from_bytes(hashlib.sha256(path.encode()).digest()[:8], "little")


def unit_samples(
    mode: str, n: int, distributions: list[Distribution], seed: int
) -> NDArray[np.float64]:
    """Points of the unit hypercube, one row per sample, one column per dimension.

    ``random``: each path draws from its own PCG64 stream seeded by (seed,
    the path's key), so its values do not change when another input is added
    or the inputs are reordered, and the first k of n samples are those of a
    study with k. ``sobol`` (scrambled, ``random_base2``) and ``lhs`` draw all
    dimensions together, in the order the paths are written.

    Returns
    -------
    ndarray, shape (n, sum of dims)
        In [2⁻⁵³, 1 − 2⁻⁵³].
    """
    dims = sum(d.dims for d in distributions)
    if mode == "random":
        blocks = [
            np.random.default_rng([seed, path_key(d.path)]).random((n, d.dims))
            for d in distributions
        ]
        u = np.concatenate(blocks, axis=1) if blocks else np.zeros((n, 0))
    else:
        from scipy.stats import qmc

        if mode == "sobol":
            u = qmc.Sobol(dims, scramble=True, rng=seed).random_base2(int(math.log2(n)))
        else:
            u = qmc.LatinHypercube(dims, rng=seed).random(n)
    return np.clip(u, _EDGE, 1.0 - _EDGE)


def draw(mode: str, n: int, distributions: list[Distribution], seed: int) -> list[dict[str, Any]]:
    """``n`` samples: each a mapping path → value, in the order of the paths.

    Raises
    ------
    ConfigError
        For an unknown mode.
    """
    if mode not in SAMPLING_MODES:
        raise ConfigError(f"sweep.mode: expected one of {', '.join(SAMPLING_MODES)}, got {mode!r}")
    u = unit_samples(mode, n, distributions, seed)
    columns: dict[str, list[Any]] = {}
    start = 0
    for d in distributions:
        columns[d.path] = d.ppf(u[:, start : start + d.dims])
        start += d.dims
    return [{p: v[i] for p, v in columns.items()} for i in range(n)]


def sample_key(values: dict[str, Any]) -> str:
    """8 hex digits of the values of a case: its id changes when its values change."""
    text = json.dumps(values, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def flat_columns(path: str, value: Any) -> dict[str, Any]:
    """The summary columns of one swept value: numbers stay, lists become one column each.

    A list of numbers (a vector) gives ``path[0]``, ``path[1]``, …; a list of
    such lists (a matrix) ``path[0][1]``, …; any other list or table is one
    column holding its JSON text — never a Python repr.
    """
    if isinstance(value, list) and value and all(_is_number(x) for x in value):
        return {f"{path}[{k}]": x for k, x in enumerate(value)}
    if (
        isinstance(value, list)
        and value
        and all(isinstance(r, list) and r and all(_is_number(x) for x in r) for r in value)
    ):
        return {f"{path}[{i}][{k}]": x for i, r in enumerate(value) for k, x in enumerate(r)}
    if isinstance(value, list | dict):
        return {path: json.dumps(value, sort_keys=True)}
    return {path: value}


def flat_values(values: dict[str, Any]) -> dict[str, Any]:
    """:func:`flat_columns` of every swept path of a case, in order."""
    out: dict[str, Any] = {}
    for path, value in values.items():
        out.update(flat_columns(path, value))
    return out


def sweep_entries(
    mode: str, entries: dict[str, Any], samples: int | None, seed: int | None
) -> tuple[dict[str, list[Any]], list[Distribution], list[str]]:
    """The ``[sweep]`` paths: value lists (a grid or zip), distributions, and the problems.

    Every problem is a line naming ``sweep.<path>``, the value and what was
    expected: a distribution outside a sampling mode, a sampling mode without
    ``samples`` or without a distribution, ``samples``/``seed`` in a grid.
    """
    out: dict[str, list[Any]] = {}
    dists: list[Distribution] = []
    errors: list[str] = []
    sampling = mode in SAMPLING_MODES
    typos = set()  # the settings misspelt (sed = 3: did you mean 'seed'?)
    for path, vals in entries.items():
        name = _short(path)
        typo = setting_typo(path)
        if typo is not None:
            typos.add(typo[0])
            errors.append(typo[1])
        elif not all(p for p in path.split(".")):
            errors.append(f"sweep.{name}: not a dotted path")
        elif is_distribution(vals) and not sampling:
            errors.append(
                f"sweep.{name}: a distribution needs mode = 'random', 'sobol' or 'lhs' "
                f"(mode is {mode!r}), got {echo(vals)}"
            )
        elif is_distribution(vals):
            try:
                dists.append(parse_distribution(path, vals))
            except ConfigError as exc:
                errors.append(str(exc))
        elif not isinstance(vals, list) or not vals:
            alt = " or a distribution table ({ normal = [mean, sd] }, …)" if sampling else ""
            errors.append(
                f"sweep.{name}: expected a non-empty list of values{alt}, got {echo(vals)}"
            )
        else:
            out[path] = vals
    if sampling and samples is None and "samples" not in typos:  # said once, as the typo
        errors.append(f"sweep.samples: required for mode {mode!r} (how many draws)")
    if sampling and not any(is_distribution(v) for v in entries.values()):
        errors.append(
            f"sweep: mode {mode!r} draws from distributions, but no path has one "
            '(e.g. "mechanism.platform.mass" = { normal = [561.0, 20.0] })'
        )
    if not sampling:
        errors += [
            f"sweep.{key}: only with mode 'random', 'sobol' or 'lhs' (mode is {mode!r})"
            for key, value in (("samples", samples), ("seed", seed))
            if value is not None
        ]
        if samples is not None or seed is not None or any(map(is_distribution, entries.values())):
            errors.append(
                f"sweep.mode: {mode!r} lists the values of each path; to draw samples from "
                'distributions, write mode = "random", "sobol" or "lhs" in [sweep]'
            )
    return out, dists, errors


def sweep_table_problems(table: Any) -> list[str]:
    """The problems of a ``[sweep]`` table's paths when its settings are themselves wrong.

    A study file whose own keys fail (``samples = 0``, ``seed = -2``, or a
    field elsewhere) is not read into a ``SweepConfig``; its paths'
    distributions and value lists are checked from the table as written, so
    their problems are listed with the settings' (:func:`sweep_entries`),
    not after those are fixed. An unknown ``mode`` (said by the file's check)
    leaves the paths unchecked: what they should be depends on it.
    """
    if not isinstance(table, dict):
        return []
    mode = table.get("mode", "grid")
    if mode not in (*GRID_MODES, *SAMPLING_MODES):
        return []
    entries = {k: v for k, v in table.items() if k not in SWEEP_SETTINGS}
    problems = sweep_entries(mode, entries, table.get("samples"), table.get("seed"))[2]
    lists = {p: v for p, v in entries.items() if isinstance(v, list)}
    unequal = zip_length_problem(lists) if mode == "zip" else None
    return problems + ([unequal] if unequal else [])


def zip_length_problem(values: Mapping[str, Sequence[Any]]) -> str | None:
    """What is wrong with a ``zip`` sweep's value lists of unequal length, or None."""
    lengths = {p: len(v) for p, v in values.items()}
    if len(set(lengths.values())) <= 1:
        return None
    detail = ", ".join(f"{p}: {n}" for p, n in lengths.items())
    return f"sweep: mode 'zip' needs lists of equal length, got {detail}"


@dataclass(frozen=True)
class SamplingPlan:
    """The draws of a sampling study.

    Attributes
    ----------
    mode : str
        ``random``, ``sobol`` or ``lhs``.
    samples : int
        Draws per grid point (``sobol``: ``requested`` rounded up to a power of 2).
    requested : int
        ``[sweep] samples`` as written.
    seed : int
        ``[sweep] seed`` (default :data:`DEFAULT_SEED`).
    distributions : list of Distribution
        The sampled inputs, in file order.
    notes : list of str
        What was changed from the file (the Sobol' rounding), for the report.
    """

    mode: str
    samples: int
    requested: int
    seed: int
    distributions: list[Distribution]
    notes: list[str]

    def check_count(self, grid_points: int, max_cases: int) -> None:
        """Refuse more than ``max_cases`` cases (grid points × samples), before drawing.

        Raises
        ------
        ConfigError
            Naming the count.
        """
        n = grid_points * self.samples
        if n > max_cases:
            fits = max_cases // grid_points
            if self.mode == "sobol":  # balanced at a power of 2 only
                fits = 2 ** int(math.log2(fits)) if fits >= 1 else 0
            fewer = f", or draw at most samples = {fits}" if fits >= 1 else ""
            if fewer and self.mode == "sobol":
                fewer += " (a power of 2, as mode 'sobol' needs)"
            raise ConfigError(
                f"sweep: {n} cases ({grid_points} grid points × {self.samples} samples, mode "
                f"{self.mode!r}); a study has at most {max_cases} cases: split it into "
                f"several studies{fewer}"
            )

    def combine(
        self, grid: list[dict[str, Any]]
    ) -> list[tuple[dict[str, Any], dict[str, Any], str]]:
        """Every grid point with every draw, grid-major.

        Returns
        -------
        list of (applied, shown, key)
            The values written into the case (path → value), the values shown
            in the summary (with ``sample``, the draw's index) and the
            :func:`sample_key` of the shown ones (part of the case id).
        """
        draws = draw(self.mode, self.samples, self.distributions, self.seed)
        out = []
        for point in grid:
            for j, values in enumerate(draws):
                shown = {**point, "sample": j, **values}
                out.append(({**point, **values}, shown, sample_key(shown)))
        return out

    def samples_column(self, column: str) -> bool:
        """Whether a summary column holds a sampled input (a path, or an element of one)."""
        return any(column == d.path or column.startswith(f"{d.path}[") for d in self.distributions)


def sampling_plan(
    mode: str, samples: int, seed: int | None, distributions: list[Distribution]
) -> SamplingPlan:
    """The plan of a sampling sweep; a Sobol' count not a power of 2 is rounded up (logged)."""
    n, note = effective_samples(mode, samples)
    if note:
        log.warning("%s", note)
    return SamplingPlan(
        mode,
        n,
        samples,
        DEFAULT_SEED if seed is None else seed,
        distributions,
        [note] if note else [],
    )
