"""Typed, frozen options of every allocation method.

One dataclass per method; its fields are the option names a case file's
``[allocation]`` table (and ``[limits]``, for the bounds) may give it, and
:data:`allocation.OPTIONS` is derived from them. ``from_mapping`` reads
today's case-file mapping and refuses, by field name, a key the method does
not read; construction checks what can be checked without the problem (a
rule, a layout, the internal-force bound). What depends on the problem — the
drive bounds and scales per actuator, the weights per component, an f_ref
array's shape, whether a solver backend is installed — is checked when the
strategy resolves the options against the problem (:mod:`allocation.bounds`).
Every message is a :class:`~posture_align.errors.ConfigError` naming the field.

Every strategy's ``allocate(problem, options)`` takes either its options
object or a mapping (converted with :meth:`MethodOptions.coerce`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Self

import numpy as np

from posture_align.errors import ConfigError

#: Rules of ``polygon``.
RULES = ("nearest", "center", "minmax")
#: QP layouts of ``qp`` and ``minmax``.
LAYOUTS = ("block", "sample")
#: Named references f_ref.
REFERENCES = ("dc", "mp")


class FrozenMapping(Mapping[str, Any]):
    """A read-only, hashable copy of a mapping (an option's settings, weights by name)."""

    def __init__(self, items: Mapping[str, Any]) -> None:
        self._items = {k: freeze(v) for k, v in items.items()}

    def __getitem__(self, key: str) -> Any:
        return self._items[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __hash__(self) -> int:
        return hash(tuple((k, _value_key(v)) for k, v in self._items.items()))

    def __repr__(self) -> str:
        return f"FrozenMapping({self._items!r})"


def freeze(value: Any) -> Any:
    """``value`` made immutable: mappings frozen, lists as tuples, arrays read-only copies."""
    if isinstance(value, FrozenMapping):
        return value
    if isinstance(value, Mapping):
        return FrozenMapping(value)
    if isinstance(value, list | tuple):
        return tuple(freeze(v) for v in value)
    if isinstance(value, np.ndarray):
        array = value.copy()
        array.setflags(write=False)
        return array
    return value


def _value_key(value: Any) -> Any:
    """A hashable stand-in for a frozen value that compares arrays by value."""
    if isinstance(value, np.ndarray):
        return ("ndarray", value.shape, value.dtype.str, value.tobytes())
    if isinstance(value, FrozenMapping):
        return ("mapping", tuple((k, _value_key(v)) for k, v in value.items()))
    if isinstance(value, tuple):
        return ("tuple", tuple(_value_key(v) for v in value))
    return value


def refuse_unknown_options(
    options: Mapping[str, Any], method: str, known: tuple[str, ...]
) -> None:
    """Raise ConfigError for an option ``method`` does not read (a typo would pass silently)."""
    for key in options:
        if key not in known:
            shown = repr(options[key])
            shown = shown if len(shown) <= 60 else shown[:57] + "..."
            raise ConfigError(
                f"allocation.{key}: not an option of method {method!r} (got {shown}); "
                + (f"known: {', '.join(known)}" if known else "it takes none")
            )


@dataclass(frozen=True, eq=False)
class MethodOptions(Mapping[str, Any]):
    """Base of the options of one allocation method (``method`` names it).

    An options object is also a read-only mapping of its fields, so code
    that reads options as a mapping (``opts["rule"]``, ``{**opts}``) keeps
    working; to change one, use :func:`dataclasses.replace`.
    """

    method: ClassVar[str] = ""

    def __post_init__(self) -> None:
        # Deeply immutable and hashable: a frozen dataclass whose dict could change
        # under it is not frozen. object.__setattr__ is how a frozen dataclass sets
        # its own fields.
        for f in fields(self):
            object.__setattr__(self, f.name, freeze(getattr(self, f.name)))

    def _key(self) -> tuple[Any, ...]:
        return (type(self), tuple(_value_key(getattr(self, f.name)) for f in fields(self)))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MethodOptions):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __getitem__(self, name: str) -> Any:
        if name not in self.names():
            raise KeyError(name)
        return getattr(self, name)

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The option names, in field order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_mapping(cls, options: Mapping[str, Any]) -> Self:
        """The options from a case-file mapping; an unknown key is refused by name.

        Raises
        ------
        ConfigError
            ``allocation.<key>: not an option of method ...``, or a value
            refused by construction.
        """
        refuse_unknown_options(options, cls.method, cls.names())
        return cls(**dict(options))

    @classmethod
    def coerce(cls, options: MethodOptions | Mapping[str, Any] | None) -> Self:
        """``options`` as this class: itself, converted from a mapping, or the defaults."""
        if options is None:
            return cls()
        if type(options) is cls:
            return options
        if isinstance(options, MethodOptions):
            raise ConfigError(
                f"allocation: {type(options).__name__} are the options of method "
                f"{options.method!r}, not of {cls.method!r} (expected {cls.__name__} or a mapping)"
            )
        if isinstance(options, Mapping):
            return cls.from_mapping(options)
        raise ConfigError(
            f"allocation: expected {cls.__name__} or a mapping of options for method "
            f"{cls.method!r}, got {type(options).__name__}"
        )


@dataclass(frozen=True, eq=False)
class MpOptions(MethodOptions):
    """``mp`` takes no options."""

    method: ClassVar[str] = "mp"


@dataclass(frozen=True, eq=False)
class DcOptions(MethodOptions):
    """``dc`` takes no options."""

    method: ClassVar[str] = "dc"


@dataclass(frozen=True, eq=False)
class DcFullOptions(MethodOptions):
    """``dc-full`` takes no options."""

    method: ClassVar[str] = "dc-full"


@dataclass(frozen=True, eq=False)
class WpinvOptions(MethodOptions):
    """Options of ``wpinv``.

    Attributes
    ----------
    weights : array_like, shape (m,) or (n, m), or mapping of component to weight
        Positive diagonal of W; components a mapping does not name weigh 1.
        Default: all 1, which is ``mp``.
    """

    method: ClassVar[str] = "wpinv"
    weights: Any = None


def _check_internal_force(raw: Any) -> None:
    if raw is None:
        return
    try:
        r = float(raw)
    except (TypeError, ValueError):
        r = math.nan
    if isinstance(raw, bool) or not (math.isfinite(r) and r > 0.0):
        raise ConfigError(
            f"limits.internal_force: expected a finite bound > 0 in N, got {raw!r} "
            "(for no practical bound give a large value)"
        )


def _check_choice(name: str, raw: Any, choices: tuple[str, ...]) -> None:
    if not isinstance(raw, str) or raw not in choices:
        raise ConfigError(f"allocation.{name}: expected one of {', '.join(choices)}, got {raw!r}")


@dataclass(frozen=True, eq=False)
class LimitOptions(MethodOptions):
    """Options shared by the limit-aware methods ``qp``, ``minmax`` and ``polygon``.

    Attributes
    ----------
    drive_bounds : array_like, shape (n_act, 2), or mapping of actuator to [lower, upper]
        Driving-force bounds, N, in ``problem.actuator_names`` order. Actuators
        a mapping does not name keep the problem's default
        (``AllocationProblem.default_drive_bounds``, by axis direction:
        MODEL.md §8).
    internal_force : float or None
        Bound r on ‖f_int‖₂, N, finite and > 0. Default: the problem's
        (500 N, MODEL.md §6).
    f_ref : {"dc", "mp"} or array_like, shape (n, m) or (m,)
        Reference joint forces, N. Default ``"dc"``.
    """

    drive_bounds: Any = None
    internal_force: float | None = None
    f_ref: Any = "dc"

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_internal_force(self.internal_force)
        if isinstance(self.f_ref, str) and self.f_ref not in REFERENCES:
            raise ConfigError(
                f"allocation.f_ref: unknown reference {self.f_ref!r}; expected 'dc', 'mp' or "
                "an array of forces of shape (n, m) or (m,) N"
            )


def _check_solver(solver: Any, solver_options: Any) -> None:
    if solver is not None and not isinstance(solver, str):
        raise ConfigError(f"allocation.solver: expected a qpsolvers backend name, got {solver!r}")
    if not isinstance(solver_options, Mapping):
        raise ConfigError(
            f"allocation.solver_options: expected a mapping of {solver or 'backend'} settings, "
            f"got {solver_options!r}"
        )


@dataclass(frozen=True, eq=False)
class QpOptions(LimitOptions):
    """Options of ``qp`` (and those of :class:`LimitOptions`).

    Attributes
    ----------
    weights : array_like or mapping, optional
        Diagonal of W in the objective (as for ``wpinv``). Default ones.
    solver : str
        A qpsolvers backend name. Default ``"osqp"``.
    solver_options : mapping
        Extra backend settings, over :data:`allocation.qp.SOLVER_DEFAULTS`.
    layout : {"block", "sample"}
        Block QPs over many samples, or one QP per sample.
    """

    method: ClassVar[str] = "qp"
    weights: Any = None
    solver: str = "osqp"
    solver_options: Mapping[str, Any] = field(default_factory=dict)
    layout: str = "block"

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_solver(self.solver, self.solver_options)
        _check_choice("layout", self.layout, LAYOUTS)


@dataclass(frozen=True, eq=False)
class MinmaxOptions(LimitOptions):
    """Options of ``minmax`` (and those of :class:`LimitOptions`).

    Attributes
    ----------
    scale : array_like, shape (n_act,), or mapping of actuator name to scale, optional
        Scales s_k, N, one for both signs of the drive. Default the bound on
        the drive's side (:func:`allocation.bounds.scales`).
    solver : str, optional
        A qpsolvers backend name. Default ``"clarabel"`` when installed, else
        ``"osqp"`` (see :mod:`allocation.minmax`).
    solver_options : mapping
        Extra backend settings.
    layout : {"block", "sample"}
        As for ``qp``.
    optimum_rtol : float, optional
        How far above its minimum τ₁ the largest scaled drive may be, relative,
        to take the forces of least internal force (the tie-break): the result's
        is at most τ₁ (1 + optimum_rtol) + 1e-9. Default (None)
        :data:`allocation.minmax_tiebreak.OPTIMUM_RTOL`, 1e-3 (0.1 %); 0 keeps
        the minimum itself, of least internal force among its ties. From 0 to 0.1.
    """

    method: ClassVar[str] = "minmax"
    scale: Any = None
    solver: str | None = None
    solver_options: Mapping[str, Any] = field(default_factory=dict)
    layout: str = "block"
    optimum_rtol: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_solver(self.solver, self.solver_options)
        _check_choice("layout", self.layout, LAYOUTS)
        raw = self.optimum_rtol
        if raw is not None and (
            isinstance(raw, bool)
            or not isinstance(raw, int | float)
            or not math.isfinite(raw)
            or not 0.0 <= raw <= 0.1
        ):
            raise ConfigError(
                f"allocation.optimum_rtol: {raw!r}; expected a number from 0 (the minimum "
                "itself) to 0.1 (10 % above it), e.g. 0.001"
            )


@dataclass(frozen=True, eq=False)
class PolygonOptions(LimitOptions):
    """Options of ``polygon`` (and those of :class:`LimitOptions`).

    Attributes
    ----------
    scale : array_like, shape (n_act,), or mapping, optional
        Scales s_k of the ``minmax`` rule, N.
    rule : {"nearest", "center", "minmax"}
        Which point of the feasible set (see :mod:`allocation.polygon`).
    """

    method: ClassVar[str] = "polygon"
    scale: Any = None
    rule: str = "nearest"

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_choice("rule", self.rule, RULES)


#: Any method's options.
AllocationOptions = (
    MpOptions
    | DcOptions
    | DcFullOptions
    | WpinvOptions
    | QpOptions
    | MinmaxOptions
    | PolygonOptions
)

#: Method name → its options class.
OPTION_CLASSES: dict[str, type[MethodOptions]] = {
    cls.method: cls
    for cls in (
        MpOptions,
        WpinvOptions,
        DcOptions,
        DcFullOptions,
        QpOptions,
        MinmaxOptions,
        PolygonOptions,
    )
}


def options_for(method: str, options: MethodOptions | Mapping[str, Any] | None) -> MethodOptions:
    """The typed options of ``method`` from ``options`` (an options object or a mapping).

    Parameters
    ----------
    method : str
        A registered allocation method (``"qp"``, ``"dc"``, …).
    options : MethodOptions, mapping or None
        Its options: an object of its options class, a case-file mapping of
        option name to value, or None for the defaults.

    Returns
    -------
    MethodOptions
        The options object of ``method``'s class (e.g. :class:`QpOptions`).

    Raises
    ------
    ConfigError
        For an unknown method, an option the method does not read, or an
        options object of another method.
    """
    try:
        cls = OPTION_CLASSES[method]
    except KeyError:
        raise ConfigError(
            f"allocation.method: unknown method {method!r}; known: {', '.join(OPTION_CLASSES)}"
        ) from None
    return cls.coerce(options)


__all__ = [
    "LAYOUTS",
    "OPTION_CLASSES",
    "RULES",
    "AllocationOptions",
    "DcFullOptions",
    "DcOptions",
    "LimitOptions",
    "MethodOptions",
    "MinmaxOptions",
    "MpOptions",
    "PolygonOptions",
    "QpOptions",
    "WpinvOptions",
    "options_for",
    "refuse_unknown_options",
]
