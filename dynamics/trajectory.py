"""Sampled platform trajectories q(t) in a machine's coordinates, with their time derivatives.

A :class:`Trajectory` holds the independent coordinates of MODEL.md §8 (Pose)
— a :class:`dynamics.pose.PoseCoordinates`: the paper's z, α, β
(:data:`Z_ALPHA_BETA`, the default), or any other machine's — and
their first and second time derivatives at the sample times. It is built
from formulas of ``t`` (exact derivatives, :mod:`dynamics.expression`), from a
CSV file (:mod:`dynamics.trajectory_csv`), or as the paper's reference case
(MODEL.md §7, Eq. 69).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dynamics.expression import parse_expression
from dynamics.pose import Z_ALPHA_BETA, PoseCoordinates
from posture_align.errors import ConfigError

__all__ = [
    "MAX_SAMPLES",
    "PAPER_ALPHA",
    "PAPER_BETA",
    "PAPER_Z",
    "Trajectory",
    "check_times",
    "paper_trajectory",
    "trajectory_from_formulas",
    "time_grid",
    "trajectory_from_expressions",
]

#: Largest number of samples :func:`time_grid` produces.
MAX_SAMPLES = 50_000_000
#: The paper's reference motion (MODEL.md §7, Eq. 69): z in m, α and β in rad.
PAPER_Z = "1.240 + 0.060*sin(t)"
PAPER_ALPHA = "t/300"
PAPER_BETA = "t/600"
#: Time span of the reference motion, s.
PAPER_DURATION = 20.0

_INTEGRAL_TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Platform coordinates and their time derivatives at sample times.

    Build one with :meth:`from_arrays` (which validates) or one of the module
    functions; the arrays are read-only.

    Attributes
    ----------
    t : numpy.ndarray, shape (n,)
        Sample times, strictly increasing, s.
    q : numpy.ndarray, shape (n, dimension)
        Coordinates, in the order of ``coordinates.names`` (m for x, y, z; rad
        for α, β, γ).
    qd : numpy.ndarray, shape (n, dimension)
        First time derivatives (m/s, rad/s).
    qdd : numpy.ndarray, shape (n, dimension)
        Second time derivatives (m/s², rad/s²).
    coordinates : PoseCoordinates
        Which coordinates the columns are; :data:`Z_ALPHA_BETA` by default.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    coordinates: PoseCoordinates = Z_ALPHA_BETA

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    @classmethod
    def from_arrays(
        cls,
        t: ArrayLike,
        q: ArrayLike,
        qd: ArrayLike,
        qdd: ArrayLike,
        field: str = "trajectory",
        coordinates: PoseCoordinates = Z_ALPHA_BETA,
    ) -> Trajectory:
        """Validate arrays and build a trajectory from them.

        Parameters
        ----------
        t : array_like, shape (n,)
            Sample times, s; at least 2, finite and strictly increasing.
        q, qd, qdd : array_like, shape (n, dimension)
            Coordinates (m for x, y, z; rad for α, β, γ) and their first and second
            time derivatives; finite.
        field : str, optional
            Configuration field named in error messages.
        coordinates : PoseCoordinates, optional
            Which coordinates the columns are.

        Returns
        -------
        Trajectory
            A trajectory holding read-only float64 copies of the arrays.

        Raises
        ------
        ConfigError
            If a shape is wrong, a value is not finite or ``t`` is not
            strictly increasing.
        """
        times = check_times(t, f"{field}.t")
        arrays = {}
        for name, value in (("q", q), ("qd", qd), ("qdd", qdd)):
            array = np.array(value, dtype=np.float64)
            if array.shape != (times.size, coordinates.dimension):
                raise ConfigError(
                    f"{field}.{name}: shape {array.shape}; expected "
                    f"({times.size}, {coordinates.dimension}) for {' '.join(coordinates.names)}"
                )
            if not np.all(np.isfinite(array)):
                row = int(np.flatnonzero(~np.isfinite(array).all(axis=1))[0])
                raise ConfigError(
                    f"{field}.{name}: sample {row} is {array[row].tolist()}; "
                    "expected finite values"
                )
            array.setflags(write=False)
            arrays[name] = array
        return cls(times, arrays["q"], arrays["qd"], arrays["qdd"], coordinates)


def check_times(t: ArrayLike, field: str) -> NDArray[np.float64]:
    """Validate sample times.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s.
    field : str
        Configuration field named in error messages.

    Returns
    -------
    numpy.ndarray, shape (n,)
        A read-only float64 copy of ``t``.

    Raises
    ------
    ConfigError
        If ``t`` is not 1-D, has fewer than 2 samples, a non-finite value or a
        step that is not strictly positive.
    """
    times = np.array(t, dtype=np.float64)
    if times.ndim != 1 or times.size < 2:
        raise ConfigError(f"{field}: shape {times.shape}; expected (n,) with n >= 2 samples")
    if not np.all(np.isfinite(times)):
        index = int(np.flatnonzero(~np.isfinite(times))[0])
        raise ConfigError(
            f"{field}: sample {index} is {float(times[index])!r}; expected a finite time"
        )
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        index = int(np.flatnonzero(steps <= 0.0)[0]) + 1
        raise ConfigError(
            f"{field}: sample {index} is t = {float(times[index])!r} s, not after "
            f"t = {float(times[index - 1])!r} s; "
            "expected strictly increasing times"
        )
    times.setflags(write=False)
    return times


def time_grid(
    start: float, stop: float, step: float, field: str = "trajectory.time"
) -> NDArray[np.float64]:
    """Evenly spaced sample times from ``start``, including ``stop`` when it falls on the grid.

    Parameters
    ----------
    start, stop : float
        First time and end of the span, s; ``stop > start``.
    step : float
        Spacing, s; ``step > 0``. When ``(stop - start) / step`` is an integer
        to within 1e-9 relative, the last sample is exactly ``stop``; otherwise
        the grid ends at the last whole step before ``stop``.
    field : str, optional
        Configuration field named in error messages.

    Returns
    -------
    numpy.ndarray, shape (n,)
        Sample times, s, built with :func:`numpy.linspace` (no accumulation).

    Raises
    ------
    ConfigError
        If a value is not finite, ``step <= 0``, ``stop <= start``, or the grid
        would have fewer than 2 or more than ``MAX_SAMPLES`` samples.
    """
    values = {}
    for name, value in (("start", start), ("stop", stop), ("step", step)):
        try:
            number = float(value)
            shown = repr(number)
        except (TypeError, ValueError):
            number, shown = math.nan, repr(value)
        if isinstance(value, bool) or not math.isfinite(number):
            shown = repr(value) if isinstance(value, bool) else shown
            raise ConfigError(f"{field}: {name} = {shown}; expected a finite number of seconds")
        values[name] = number
    start, stop, step = values["start"], values["stop"], values["step"]
    if step <= 0.0:
        raise ConfigError(f"{field}: step = {step!r} s; expected a step > 0")
    if stop <= start:
        raise ConfigError(
            f"{field}: stop = {stop!r} s with start = {start!r} s; expected stop > start"
        )
    span = (stop - start) / step
    if not span < MAX_SAMPLES or round(span) + 1 > MAX_SAMPLES:
        raise ConfigError(
            f"{field}: start = {start!r}, stop = {stop!r}, step = {step!r} s gives about "
            f"{span + 1:.3g} samples; expected at most {MAX_SAMPLES}"
        )
    intervals = round(span)
    on_grid = abs(span - intervals) <= _INTEGRAL_TOLERANCE * span
    if not on_grid:
        intervals = math.floor(span)
    if intervals < 1:
        raise ConfigError(
            f"{field}: step = {step!r} s is longer than the span {start!r} to {stop!r} s; "
            "expected at least 2 samples"
        )
    last = stop if on_grid else start + intervals * step
    return np.linspace(start, last, intervals + 1)


def trajectory_from_expressions(
    t: ArrayLike,
    *expressions: str,
    field: str = "trajectory",
    coordinates: PoseCoordinates = Z_ALPHA_BETA,
    **by_name: str,
) -> Trajectory:
    """Trajectory from formulas of time, with exact derivatives.

    The formulas come in the order of ``coordinates.names`` or by coordinate
    name: ``trajectory_from_expressions(t, "1.24", "t/300", "0")`` and
    ``trajectory_from_expressions(t, z="1.24", alpha="t/300", beta="0")``
    are the same paper-coordinate motion.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s; at least 2, strictly increasing.
    *expressions : str
        Expressions of ``t``, one per coordinate in ``coordinates.names``
        order (m for x, y, z; rad for alpha, beta, gamma); see
        :func:`dynamics.expression.parse_expression` for the language.
    field : str, optional
        Configuration prefix; errors name ``<field>.z`` and so on.
    coordinates : PoseCoordinates, optional
        The machine's independent coordinates (:attr:`Mechanism.coordinates`);
        the paper's z, alpha, beta by default.
    **by_name : str
        Expressions by coordinate name (instead of, or after, the positional ones).

    Returns
    -------
    Trajectory
        q, q̇ and q̈ at ``t``, the derivatives exact to rounding.

    Raises
    ------
    ConfigError
        If more expressions than coordinates are given, one twice, one is
        missing or not a coordinate, ``t`` is invalid, an expression does not
        parse, or an expression or one of its derivatives is not finite
        somewhere on ``t``.
    """
    names = coordinates.names
    if len(expressions) > len(names):
        raise ConfigError(
            f"{field}: {len(expressions)} expressions; expected one for each of {' '.join(names)}"
        )
    formulas = dict(zip(names, expressions, strict=False))
    twice = [n for n in by_name if n in formulas]
    if twice:
        raise ConfigError(f"{field}.{twice[0]}: given twice (in order and by name)")
    return trajectory_from_formulas(t, {**formulas, **by_name}, field, coordinates)


def trajectory_from_formulas(
    t: ArrayLike,
    formulas: Mapping[str, str],
    field: str = "trajectory",
    coordinates: PoseCoordinates = Z_ALPHA_BETA,
) -> Trajectory:
    """Trajectory from one formula of time per coordinate, with exact derivatives.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s; at least 2, strictly increasing.
    formulas : mapping of str to str
        An expression of ``t`` for each of ``coordinates.names`` (m or rad).
    field : str, optional
        Configuration prefix; errors name ``<field>.<coordinate>``.
    coordinates : PoseCoordinates, optional
        The coordinates the formulas give.

    Returns
    -------
    Trajectory
        q, q̇ and q̈ at ``t``, the derivatives exact to rounding.

    Raises
    ------
    ConfigError
        If ``t`` is invalid, a coordinate has no formula or an unknown one is
        given, an expression does not parse, or an expression or one of its
        derivatives is not finite somewhere on ``t``.
    """
    missing = [n for n in coordinates.names if n not in formulas]
    unknown = [n for n in formulas if n not in coordinates.names]
    if missing or unknown:
        wrong = f"no formula for {' '.join(missing)}" if missing else ""
        wrong += "; " if missing and unknown else ""
        wrong += f"{' '.join(unknown)} not among the coordinates" if unknown else ""
        raise ConfigError(
            f"{field}: formulas for {' '.join(formulas) or 'nothing'} ({wrong}); expected "
            f"one for each of {' '.join(coordinates.names)}"
        )
    times = check_times(t, f"{field}.time")
    jets = [
        parse_expression(formulas[name], "t", f"{field}.{name}").evaluate(times, order=2)
        for name in coordinates.names
    ]
    stacked = np.stack(jets, axis=-1)  # (3 orders, n, dimension)
    return Trajectory.from_arrays(times, stacked[0], stacked[1], stacked[2], field, coordinates)


def paper_trajectory(step: float = 0.01) -> Trajectory:
    """Build the paper's reference motion (MODEL.md §7, Eq. 69).

    z = 1.240 + 0.060 sin t (m), α = t / 300 (rad), β = t / 600 (rad) on
    t ∈ [0, 20] s.

    Parameters
    ----------
    step : float, optional
        Sample spacing, s. The default 0.01 gives 2001 samples.

    Returns
    -------
    Trajectory
        The reference trajectory with exact derivatives.
    """
    times = time_grid(0.0, PAPER_DURATION, step)
    return trajectory_from_expressions(times, PAPER_Z, PAPER_ALPHA, PAPER_BETA)
