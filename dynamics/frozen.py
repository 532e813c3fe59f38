"""Immutable data: read-only float arrays and value equality for frozen dataclasses.

The machine's parts (:mod:`dynamics.mechanism`) and its limits
(:mod:`dynamics.limits`) hold their arrays read-only, so that values derived
from them and cached cannot go stale, and compare by value.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posture_align.errors import ConfigError


def read_only(array: NDArray[Any]) -> NDArray[Any]:
    """``array`` made read-only, so that nothing derived from it can go stale."""
    array.setflags(write=False)
    return array


def frozen_array(value: ArrayLike, shape: tuple[int, ...], field: str) -> NDArray[np.float64]:
    """A read-only float64 copy of ``value``, checked to have ``shape``.

    Parameters
    ----------
    value : array_like
        The data.
    shape : tuple of int
        The shape expected.
    field : str
        Name of the field, for messages.

    Raises
    ------
    ConfigError
        If ``value`` is not numeric or has another shape.
    """
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{field}: {value!r} is not numeric; expected shape {shape}") from exc
    if array.shape != shape:
        raise ConfigError(f"{field}: shape {array.shape}; expected {shape}")
    return read_only(array)


def _value_key(value: object) -> object:
    """A hashable stand-in for a field value that compares arrays by value."""
    if isinstance(value, np.ndarray):
        return ("ndarray", value.shape, tuple(value.ravel().tolist()))
    return value


class ValueEquality:
    """``==`` and ``hash`` of a frozen dataclass over its fields, arrays by value.

    The generated dataclass ``__eq__`` compares tuples of fields, which raises
    for numpy arrays; the arrays here are read-only, so a hash over their
    values stays valid.
    """

    def _key(self) -> tuple[object, ...]:
        return tuple(_value_key(getattr(self, f.name)) for f in fields(self))  # type: ignore[arg-type]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ValueEquality) or other.__class__ is not self.__class__:
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __setstate__(self, state: dict[str, object]) -> None:
        """Unpickling and ``copy.deepcopy``: the arrays come back read-only."""
        for value in state.values():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)
        self.__dict__.update(state)
