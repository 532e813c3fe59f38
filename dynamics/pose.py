"""The platform's pose coordinates as one object (MODEL.md §1 Pose, §8).

A pose is always six coordinates q = (x, y, z, α, β, γ): P = (x, y, z) the
position of O_t in the global frame and R = Rz(γ) Ry(β) Rx(α). A machine
names some of them as its independent coordinates (those of a trajectory or
a path); the others are dependent and follow from its closure, the
constraints (S_p − O_p)·e = 0 along the directions e that positioner p's
stack lacks (:class:`Closure`). :class:`PoseCoordinates` is that choice: the
names, their number, and the pose and its rates from them, batched over
samples.

:data:`Z_ALPHA_BETA` is the paper's choice (MODEL.md §1): q = (z, α, β), the
platform does not turn about z (γ ≡ 0), and x, y follow from the joints held
along x and y (paper Eq. 2), differentiated exactly: v_P and a_P come from
the time derivatives of the closure, without finite differences.

This module depends on nothing of the mechanism: a layout passes its closure
in (``Mechanism.closure``), so that the dependency runs mechanism → pose.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from posture_align.errors import ConfigError

__all__ = [
    "FULL_COORDINATES",
    "Z_ALPHA_BETA",
    "Closure",
    "PoseCoordinates",
    "PoseRates",
    "angular_rates",
    "cross",
    "rotation",
    "rotation_entries",
]

Array = NDArray[np.float64]

#: The six pose coordinates of MODEL.md §8, in this order: x, y, z (m) and α, β, γ (rad).
FULL_COORDINATES = ("x", "y", "z", "alpha", "beta", "gamma")
_TRANSLATIONS = ("x", "y", "z")
_AXIS = {"x": 0, "y": 1, "z": 2}


def cross(a: Array, b: Array) -> Array:
    """Cross product over the last axis (length 3), broadcast; faster than np.cross here."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _elementary(axis: int, angle: Any, library: Any) -> list[list[Any]]:
    """The rotation by ``angle`` about global axis ``axis`` (0, 1, 2), as rows of entries."""
    i, j = (axis + 1) % 3, (axis + 2) % 3  # the plane it turns, right-handed
    R: list[list[Any]] = [[1.0 if r == c else 0.0 for c in range(3)] for r in range(3)]
    R[i][i], R[i][j] = library.cos(angle), -library.sin(angle)
    R[j][i], R[j][j] = library.sin(angle), library.cos(angle)
    return R


def _is(value: Any, number: float) -> bool:
    """Whether ``value`` is the literal ``number`` (a Python float, not an array or symbol)."""
    return type(value) is float and value == number


def _product(A: list[list[Any]], B: list[list[Any]]) -> list[list[Any]]:
    """A B of rows of entries, skipping literal zeros and ones (of elementary rotations).

    Each entry sums its terms left to right, as CasADi's ``mtimes`` does.
    """
    out: list[list[Any]] = []
    for i in range(len(A)):
        row = []
        for j in range(len(B[0])):
            terms = []
            for k in range(len(B)):
                a, b = A[i][k], B[k][j]
                if _is(a, 0.0) or _is(b, 0.0):
                    continue
                terms.append(b if _is(a, 1.0) else a if _is(b, 1.0) else a * b)
            entry = terms[0] if terms else 0.0
            for t in terms[1:]:
                entry = entry + t
            row.append(entry)
        out.append(row)
    return out


def rotation_entries(alpha: Any, beta: Any, library: Any = np) -> list[list[Any]]:
    """The entries of R = Ry(β) Rx(α) (γ = 0), rows of columns, in generic arithmetic.

    The one formula of the rotation: the product of the elementary rotations,
    their zeros and ones skipped. :func:`rotation` fills an array with it, the
    optimal control (:mod:`planner.casadi_model`) builds CasADi expressions
    from it.

    Parameters
    ----------
    alpha, beta : array_like or CasADi expression
        α and β, rad; numpy arrays of any shape, or symbols.
    library : module
        Where ``sin`` and ``cos`` come from: :mod:`numpy` or :mod:`casadi`.

    Returns
    -------
    list of list
        ``R[i][j]``, each broadcast like ``alpha`` (the 0 is the number 0.0).
    """
    return _product(_elementary(1, beta, library), _elementary(0, alpha, library))


def rotation(alpha: Array, beta: Array) -> Array:
    """R = Ry(β) Rx(α), shape (n, 3, 3), from angles of shape (n,) in rad (γ = 0)."""
    R = np.empty(alpha.shape + (3, 3))
    for i, row in enumerate(rotation_entries(alpha, beta)):
        for j, entry in enumerate(row):
            R[..., i, j] = entry
    return R


def angular_rates(
    beta: Array, alpha_d: Array, beta_d: Array, alpha_dd: Array, beta_dd: Array
) -> tuple[Array, Array]:
    """ω and ω̇ in the global frame for R = Ry(β) Rx(α) (paper Eqs. 6–13; MODEL.md §8 at γ = 0).

    Parameters
    ----------
    beta : ndarray, shape (n,)
        β, rad.
    alpha_d, beta_d : ndarray, shape (n,)
        α̇, β̇, rad/s.
    alpha_dd, beta_dd : ndarray, shape (n,)
        α̈, β̈, rad/s².

    Returns
    -------
    omega, omega_dot : ndarray, shape (n, 3)
        rad/s and rad/s².
    """
    ad, bd, add, bdd = alpha_d, beta_d, alpha_dd, beta_dd
    cb, sb = np.cos(beta), np.sin(beta)
    omega = np.stack([cb * ad, bd, -sb * ad], axis=1)
    omega_dot = np.stack([cb * add - sb * ad * bd, bdd, -sb * add - cb * ad * bd], axis=1)
    return omega, omega_dot


@dataclass(frozen=True, eq=False)
class Closure:
    """The constraints of a layout on the pose (MODEL.md §8, Closure and mobility).

    Attributes
    ----------
    origins : ndarray, shape (n_pos, 3)
        Positioner origins O_p in the global frame, m.
    anchors : ndarray, shape (n_pos, 3)
        Spherical-joint centres λ_p in the platform frame, m.
    held : tuple of (int, int)
        (positioner position p, global axis e) of every constraint
        (S_p − O_p)·e = 0, in positioner order, then x, y, z.
    """

    origins: Array
    anchors: Array
    held: tuple[tuple[int, int], ...]


@dataclass(frozen=True, eq=False)
class PoseRates:
    """The platform pose from the coordinates, its rates and those of the ζ_p.

    Attributes
    ----------
    R : ndarray, shape (n, 3, 3)
        Rotation from the platform frame to the global frame.
    P, v_P, a_P : ndarray, shape (n, 3)
        Position of O_t (m), its velocity (m/s) and acceleration (m/s²).
    omega, omega_dot : ndarray, shape (n, 3)
        Angular velocity (rad/s) and acceleration (rad/s²), global frame.
    zeta : ndarray, shape (n, n_pos, 3)
        ζ_p = R λ_p, m.
    zeta_d : ndarray, shape (n, n_pos, 3)
        ζ̇_p = ω × ζ_p, m/s.
    zeta_dd : ndarray, shape (n, n_pos, 3)
        ζ̈_p = ω̇ × ζ_p + ω × (ω × ζ_p), m/s².
    """

    R: Array
    P: Array
    v_P: Array
    a_P: Array
    omega: Array
    omega_dot: Array
    zeta: Array
    zeta_d: Array
    zeta_dd: Array


@dataclass(frozen=True)
class PoseCoordinates:
    """A machine's independent pose coordinates and the pose they give (MODEL.md §8).

    Only the paper's choice is implemented for now, :data:`Z_ALPHA_BETA`:
    names ``("z", "alpha", "beta")``, γ ≡ 0, and x, y from the closure (Eq. 2).
    A layout with other independent coordinates needs the closure solve of
    MODEL.md §8 and is refused by name.

    Attributes
    ----------
    names : tuple of str
        The independent coordinates, in the column order of a trajectory's
        ``q``; a subset of :data:`FULL_COORDINATES`.

    Raises
    ------
    ConfigError
        On construction, for names that are not pose coordinates, repeated,
        or a choice not implemented yet.
    """

    names: tuple[str, ...]

    def __post_init__(self) -> None:
        names = tuple(self.names)
        object.__setattr__(self, "names", names)
        unknown = [n for n in names if n not in FULL_COORDINATES]
        if unknown or len(set(names)) != len(names):
            raise ConfigError(
                f"coordinates: {' '.join(names)}; expected distinct names among "
                f"{' '.join(FULL_COORDINATES)}"
            )
        if names != ("z", "alpha", "beta"):
            raise ConfigError(
                f"coordinates: {' '.join(names)} are not implemented yet; "
                "expected z alpha beta (MODEL.md §1)"
            )

    # ------------------------------------------------------------------ names

    @property
    def dimension(self) -> int:
        """Number of independent coordinates (the platform's degrees of freedom)."""
        return len(self.names)

    @property
    def full_names(self) -> tuple[str, ...]:
        """The six pose coordinates, :data:`FULL_COORDINATES`."""
        return FULL_COORDINATES

    @property
    def dependent(self) -> tuple[str, ...]:
        """The pose coordinates that follow from the closure, in :data:`FULL_COORDINATES` order."""
        return tuple(n for n in FULL_COORDINATES if n not in self.names)

    def index(self, name: str) -> int:
        """Column of coordinate ``name`` in ``q``; an unknown name lists the known ones."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ConfigError(
                f"coordinates: unknown coordinate {name!r}; the coordinates are "
                f"{' '.join(self.names)}"
            ) from None

    def vector(self, value: Any, field: str) -> Array:
        """A pose in these coordinates as an array of shape (dimension,).

        Parameters
        ----------
        value : mapping of str to float, or sequence of float
            The coordinates by name (every one of :attr:`names`, no other), or
            in their order; m and rad, finite.
        field : str
            Configuration field named in messages.

        Raises
        ------
        ConfigError
            Naming ``field``, the coordinates and their number.
        """
        expected = (
            f"expected a pose [{', '.join(self.names)}] (m, rad) of {self.dimension} finite "
            f"numbers, in this order or by name"
        )
        if isinstance(value, Mapping):
            if set(value) != set(self.names):
                raise ConfigError(f"{field}: {expected}, got {dict(value)!r}")
            value = [value[n] for n in self.names]
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            arr = np.empty(0)
        if arr.shape != (self.dimension,) or not np.all(np.isfinite(arr)):
            raise ConfigError(f"{field}: {expected}, got {value!r}")
        return arr

    @property
    def _translations(self) -> tuple[tuple[int, int], ...]:
        """(global axis, column in q) of the independent translations."""
        return tuple((_AXIS[n], k) for k, n in enumerate(self.names) if n in _TRANSLATIONS)

    # ------------------------------------------------------------------ closure

    def holding(self, closure: Closure) -> dict[int, int]:
        """For each dependent translation's global axis e, the positioner held along it.

        Parameters
        ----------
        closure : Closure
            The layout's constraints.

        Returns
        -------
        dict of int to int
            Global axis e → position p of the first positioner held along e.

        Raises
        ------
        ConfigError
            If a dependent translation is not held, or an independent one is
            (the layout does not fit these coordinates).
        """
        rows: dict[int, int] = {}
        for p, e in closure.held:
            rows.setdefault(e, p)
        dependent = {_AXIS[n] for n in _TRANSLATIONS if n not in self.names}
        if set(rows) != dependent:
            held = " ".join("xyz"[e] for e in sorted(dependent))
            raise ConfigError(
                f"mechanism: the layout must hold one spherical joint along each of {held} "
                f"and none along the other directions, so that {' '.join(self.names)} are "
                "the independent coordinates"
            )
        return rows

    # ------------------------------------------------------------------ pose

    @property
    def _angles(self) -> tuple[int, int]:
        """Columns of α and β in ``q``."""
        return self.names.index("alpha"), self.names.index("beta")

    def rotation(self, q: Array) -> Array:
        """R from the coordinates, shape (n, 3, 3), for ``q`` of shape (n, dimension)."""
        a, b = self._angles
        return rotation(q[:, a], q[:, b])

    def pose(self, q: Array, closure: Closure) -> tuple[Array, Array]:
        """Position of O_t and rotation from the coordinates.

        Parameters
        ----------
        q : ndarray, shape (n, dimension)
            The independent coordinates.
        closure : Closure
            The layout's constraints, which fix the dependent coordinates.

        Returns
        -------
        P : ndarray, shape (n, 3)
            O_t in the global frame, m.
        R : ndarray, shape (n, 3, 3)
            Rotation from the platform frame to the global frame.
        """
        R = self.rotation(q)
        zeta = np.einsum("nij,pj->npi", R, closure.anchors, optimize=True)
        P = np.empty((q.shape[0], 3))
        for e, p in self.holding(closure).items():
            P[:, e] = closure.origins[p, e] - zeta[:, p, e]
        for e, k in self._translations:
            P[:, e] = q[:, k]
        return P, R

    def pose_expr(
        self, q: Any, closure: Closure, library: Any = np
    ) -> tuple[list[Any], list[list[Any]], list[list[Any]]]:
        """P, R and the ζ_p from the coordinates, in generic arithmetic (numpy or CasADi).

        The formula of :meth:`pose` (which batches the sums ζ_p = R λ_p with
        ``einsum``, so the two agree to rounding), entry by entry: R from
        :func:`rotation_entries`, ζ_p = R λ_p summed left to right, and every
        dependent translation from its held joint, P·e = (O_p − ζ_p)·e. The
        optimal control's CasADi model (:mod:`planner.casadi_model`) is built
        from it.

        Parameters
        ----------
        q : sequence or CasADi column
            The independent coordinates, ``q[k]`` the k-th of :attr:`names`;
            each a numpy array (any shape) or a CasADi expression.
        closure : Closure
            The layout's constraints, which fix the dependent coordinates.
        library : module
            :mod:`numpy` or :mod:`casadi` (``sin``, ``cos``).

        Returns
        -------
        P : list of 3
            x, y, z of O_t in the global frame, m.
        R : list of 3 lists of 3
            ``R[i][j]``, the rotation from the platform frame to the global frame.
        zeta : list of n_pos lists of 3
            ζ_p = R λ_p, m (the spherical joints are S_p = P + ζ_p).
        """
        a, b = self._angles
        R = rotation_entries(q[a], q[b], library)
        zeta = [_product(R, [[float(c)] for c in lam]) for lam in closure.anchors]
        P: list[Any] = [None, None, None]
        for e, p in self.holding(closure).items():
            P[e] = float(closure.origins[p, e]) - zeta[p][e][0]
        for e, k in self._translations:
            P[e] = q[k]
        return P, R, [[z[0] for z in zp] for zp in zeta]

    def full(self, q: Array, closure: Closure) -> Array:
        """All six pose coordinates (x, y, z, α, β, γ), shape (n, 6), from ``q``."""
        P, _ = self.pose(q, closure)
        a, b = self._angles
        return np.column_stack([P, q[:, a], q[:, b], np.zeros(q.shape[0])])

    def rates(self, q: Array, qd: Array, qdd: Array, closure: Closure) -> PoseRates:
        """The pose and its first and second time derivatives.

        The closure's held components of S_p, differentiated twice, give the
        dependent translations' rates exactly: v_P·e = −(ω × ζ_p)·e and
        a_P·e = −(ω̇ × ζ_p + ω × (ω × ζ_p))·e.

        Parameters
        ----------
        q, qd, qdd : ndarray, shape (n, dimension)
            The coordinates and their first and second time derivatives.
        closure : Closure
            The layout's constraints.

        Returns
        -------
        PoseRates
            Arrays with the sample axis first.
        """
        a, b = self._angles
        R = rotation(q[:, a], q[:, b])
        omega, omega_dot = angular_rates(q[:, b], qd[:, a], qd[:, b], qdd[:, a], qdd[:, b])
        zeta = np.einsum("nij,pj->npi", R, closure.anchors, optimize=True)
        zeta_d = cross(omega[:, None, :], zeta)
        zeta_dd = cross(omega_dot[:, None, :], zeta) + cross(omega[:, None, :], zeta_d)
        P = np.empty((q.shape[0], 3))
        v_P = np.empty_like(P)
        a_P = np.empty_like(P)
        # (S_p − O_p)·e = 0 along a held direction e, and its time derivatives.
        for e, p in self.holding(closure).items():
            P[:, e] = closure.origins[p, e] - zeta[:, p, e]
            v_P[:, e] = -zeta_d[:, p, e]
            a_P[:, e] = -zeta_dd[:, p, e]
        for e, k in self._translations:
            P[:, e], v_P[:, e], a_P[:, e] = q[:, k], qd[:, k], qdd[:, k]
        return PoseRates(
            R=R,
            P=P,
            v_P=v_P,
            a_P=a_P,
            omega=omega,
            omega_dot=omega_dot,
            zeta=zeta,
            zeta_d=zeta_d,
            zeta_dd=zeta_dd,
        )


#: The paper's independent coordinates (MODEL.md §1): z (m), α, β (rad); γ ≡ 0.
Z_ALPHA_BETA = PoseCoordinates(("z", "alpha", "beta"))
