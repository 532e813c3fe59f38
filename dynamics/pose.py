"""The platform's pose coordinates as one object (MODEL.md §1 Pose, §8).

A pose is always six coordinates q = (x, y, z, α, β, γ): P = (x, y, z) the
position of O_t in the global frame and R = Rz(γ) Ry(β) Rx(α). A machine
names some of them as its independent coordinates (those of a trajectory or
a path); the others are dependent and follow from its closure, the
constraints (S_p − O_p)·e = 0 along the directions e that positioner p's
stack lacks (:class:`~dynamics.closure.Closure`). :class:`PoseCoordinates` is
that choice: the names, their number, and the pose and its rates from them,
batched over samples, by one of three routes (:meth:`PoseCoordinates.route`):

- ``"paper"``: z, α, β on a closure of the paper's structure (MODEL.md §1):
  one joint held along x and two along y whose centres differ only along x,
  so that γ ≡ 0, and x, y follow from the held joints in closed form
  (Eq. 2), differentiated exactly, without finite differences;
- ``"explicit"``: every angle independent and each dependent translation
  held by exactly one joint, P·e = (O_p − R λ_p)·e (a 6-DOF machine has no
  constraint at all);
- ``"closure"``: anything else, solved by batched Newton and differentiated
  exactly (:class:`~dynamics.closure.ClosedCoordinates`).

This module depends on nothing of the mechanism: a layout passes its closure
in (``Mechanism.closure``), so that the dependency runs mechanism → pose →
closure.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocation import kernels as allocation_kernels
from dynamics.closure import (
    ClosedCoordinates,
    ClosedPose,
    Closure,
    angular_acceleration,
    angular_velocity,
)
from dynamics.kernels import cross, paper_rates, ring, ring_rates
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
_ANGLES = ("alpha", "beta", "gamma")
_AXIS = {"x": 0, "y": 1, "z": 2}
#: The paper's independent coordinates, as names.
_PAPER = ("z", "alpha", "beta")


def _elementary(axis: int, angle: Any, library: Any) -> list[list[Any]]:
    """The rotation by ``angle`` about global axis ``axis`` (0, 1, 2), as rows of entries."""
    i, j = (axis + 1) % 3, (axis + 2) % 3  # the plane it turns, right-handed
    R: list[list[Any]] = [[1.0 if r == c else 0.0 for c in range(3)] for r in range(3)]
    c, s = library.cos(angle), library.sin(angle)  # once each: a pass over numpy samples
    R[i][i], R[i][j], R[j][i], R[j][j] = c, -s, s, c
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


def rotation_entries(
    alpha: Any, beta: Any, library: Any = np, gamma: Any = None
) -> list[list[Any]]:
    """The entries of R = Rz(γ) Ry(β) Rx(α), rows of columns, in generic arithmetic.

    The one formula of the rotation: the product of the elementary rotations,
    their zeros and ones skipped; without ``gamma`` (γ = 0) Rz is left out, so
    that the paper's R = Ry(β) Rx(α) keeps its structure. :func:`rotation`
    fills an array with it, the optimal control (:mod:`planner.casadi_model`)
    builds CasADi expressions from it.

    Parameters
    ----------
    alpha, beta : array_like or CasADi expression
        α and β, rad; numpy arrays of any shape, or symbols.
    library : module
        Where ``sin`` and ``cos`` come from: :mod:`numpy` or :mod:`casadi`.
    gamma : array_like or CasADi expression, optional
        γ, rad, like ``alpha``; None for γ = 0.

    Returns
    -------
    list of list
        ``R[i][j]``, each broadcast like ``alpha`` (a 0 is the number 0.0).
    """
    R = _product(_elementary(1, beta, library), _elementary(0, alpha, library))
    return R if gamma is None else _product(_elementary(2, gamma, library), R)


def rotation(alpha: Array, beta: Array, gamma: Array | None = None) -> Array:
    """R = Rz(γ) Ry(β) Rx(α), shape (n, 3, 3), from angles of shape (n,) in rad (γ = 0 if None)."""
    R = np.empty(alpha.shape + (3, 3))
    for i, row in enumerate(rotation_entries(alpha, beta, np, gamma)):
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


def _is_paper(closure: Closure) -> bool:
    """Whether ``closure`` has the paper's structure, with γ ≡ 0 for every α, β (MODEL.md §1).

    One constraint along x, two along y on joints whose centres λ differ only
    along x (and whose origins share their y): the two y rows then read
    cos α Δλ_y − sin α Δλ_z = ΔO_y at γ = 0, true for every α. Exact
    comparisons: a layout close to it takes the closure route.
    """
    axes = sorted(e for _, e in closure.held)
    if axes != [0, 1, 1]:
        return False
    p, q = (p for p, e in closure.held if e == 1)
    d_lam, d_o = closure.anchors[p] - closure.anchors[q], closure.origins[p] - closure.origins[q]
    return bool(d_lam[0] != 0.0 and d_lam[1] == 0.0 and d_lam[2] == 0.0 and d_o[1] == 0.0)


@lru_cache(maxsize=256)
def _route(names: tuple[str, ...], closure: Closure) -> str:
    """The route of :meth:`PoseCoordinates.route`, cached by closure identity."""
    if names == _PAPER and _is_paper(closure):
        return "paper"
    dependent = [n for n in FULL_COORDINATES if n not in names]
    held = sorted(e for _, e in closure.held)
    if set(dependent) <= set(_TRANSLATIONS) and held == sorted(_AXIS[n] for n in dependent):
        return "explicit"
    return "closure"


@lru_cache(maxsize=256)
def _solver(names: tuple[str, ...], closure: Closure) -> ClosedCoordinates:
    """The validated closure solve of these coordinates, cached by closure identity."""
    return ClosedCoordinates(closure, names)


@dataclass(frozen=True)
class PoseCoordinates:
    """A machine's independent pose coordinates and the pose they give (MODEL.md §8).

    Any ordered choice of distinct names among :data:`FULL_COORDINATES`;
    whether it fits a layout (as many as its degrees of freedom, J_d
    nonsingular) is the closure's business (:meth:`Closure.split`), checked
    when a :class:`~dynamics.mechanism.Mechanism` is built and by the
    closure route on first use.

    Attributes
    ----------
    names : tuple of str
        The independent coordinates, in the column order of a trajectory's
        ``q``; a subset of :data:`FULL_COORDINATES`.
    derived : bool
        True when a machine chose them by default (:meth:`Closure.split`):
        a machine built from it by :func:`dataclasses.replace` chooses anew.
        Not compared: the paper's default choice equals :data:`Z_ALPHA_BETA`.

    Raises
    ------
    ConfigError
        On construction, for names that are not pose coordinates or repeated.
    """

    names: tuple[str, ...]
    derived: bool = field(default=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        names = tuple(self.names)
        object.__setattr__(self, "names", names)
        unknown = [n for n in names if n not in FULL_COORDINATES]
        if unknown or len(set(names)) != len(names):
            raise ConfigError(
                f"coordinates: {' '.join(names)}; expected distinct names among "
                f"{' '.join(FULL_COORDINATES)}"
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

    def route(self, closure: Closure) -> str:
        """How the pose follows from these coordinates on ``closure``.

        Returns
        -------
        {"paper", "explicit", "closure"}
            The paper's closed form (Eq. 2, γ ≡ 0), explicit dependent
            translations, or the batched Newton solve (see the module text).
        """
        return _route(self.names, closure)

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
            If the dependent coordinates do not follow from held joints in
            closed form (the ``"closure"`` route).
        """
        if self.route(closure) == "closure":
            raise ConfigError(
                f"coordinates: {' '.join(self.names)}: the dependent "
                f"{' '.join(self.dependent)} do not follow from held joints in closed form "
                "on this layout; expected each dependent translation held by one joint"
            )
        rows: dict[int, int] = {}
        for p, e in closure.held:
            rows.setdefault(e, p)
        return rows

    def _closed(
        self, q: Array, qd: Array | None, qdd: Array | None, closure: Closure, guess: Any
    ) -> ClosedPose:
        return _solver(self.names, closure).solve(q, qd, qdd, guess)

    def _angles6(self, q: Array) -> Array:
        """Columns α, β, γ of the full pose from ``q`` (n, dimension) where independent, else 0."""
        out = np.zeros((q.shape[0], 3))
        for k, n in enumerate(self.names):
            if n in _ANGLES:
                out[:, _ANGLES.index(n)] = q[:, k]
        return out

    # ------------------------------------------------------------------ pose

    @property
    def _angles(self) -> tuple[int, int]:
        """Columns of α and β in ``q``."""
        return self.names.index("alpha"), self.names.index("beta")

    def rotation(self, q: Array) -> Array:
        """R from independent angles, shape (n, 3, 3), for ``q`` of shape (n, dimension).

        Without γ among the names, γ = 0 (the paper's route); α and β must be
        independent.
        """
        a, b = self._angles
        g = q[:, self.names.index("gamma")] if "gamma" in self.names else None
        return rotation(q[:, a], q[:, b], g)

    def pose(self, q: Array, closure: Closure, guess: Any = None) -> tuple[Array, Array]:
        """Position of O_t and rotation from the coordinates.

        Parameters
        ----------
        q : ndarray, shape (n, dimension)
            The independent coordinates.
        closure : Closure
            The layout's constraints, which fix the dependent coordinates.
        guess : array_like, shape (6,) or (n, 6), optional
            Start of the closure route's Newton solve (R = I by default).

        Returns
        -------
        P : ndarray, shape (n, 3)
            O_t in the global frame, m.
        R : ndarray, shape (n, 3, 3)
            Rotation from the platform frame to the global frame.
        """
        if self.route(closure) == "closure":
            cp = self._closed(q, None, None, closure, guess)
            return cp.P, cp.R
        R = self.rotation(q)
        zeta = ring(R, closure.anchors)  # the sums of rates(), so that the two agree exactly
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

        The formula of :meth:`pose` on the ``"paper"`` and ``"explicit"``
        routes (which batches the sums ζ_p = R λ_p, :func:`dynamics.kernels.ring`,
        so the two agree to rounding), entry by entry: R from :func:`rotation_entries`
        (Rz only with γ among the names), ζ_p = R λ_p summed left to right,
        and every dependent translation from its held joint,
        P·e = (O_p − ζ_p)·e. The optimal control's CasADi model
        (:mod:`planner.casadi_model`) is built from it.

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

        Raises
        ------
        ConfigError
            On the ``"closure"`` route (an implicit closure), naming the
            coordinates: it would need the closure solved symbolically.
        """
        if self.route(closure) == "closure":
            angles = [n for n in self.dependent if n in _ANGLES] or list(self.dependent)
            raise ConfigError(
                f"coordinates: {' '.join(self.names)} (dependent {' '.join(self.dependent)}): "
                f"the optimal control needs the closure solved symbolically for "
                f"{' '.join(angles)}; not supported for this layout"
            )
        a, b = self._angles
        g = q[self.names.index("gamma")] if "gamma" in self.names else None
        R = rotation_entries(q[a], q[b], library, g)
        zeta = [_product(R, [[float(c)] for c in lam]) for lam in closure.anchors]
        P: list[Any] = [None, None, None]
        for e, p in self.holding(closure).items():
            P[e] = float(closure.origins[p, e]) - zeta[p][e][0]
        for e, k in self._translations:
            P[e] = q[k]
        return P, R, [[z[0] for z in zp] for zp in zeta]

    def full(self, q: Array, closure: Closure, guess: Any = None) -> Array:
        """All six pose coordinates (x, y, z, α, β, γ), shape (n, 6), from ``q``."""
        if self.route(closure) == "closure":
            return self._closed(q, None, None, closure, guess).q
        P, _ = self.pose(q, closure)
        return np.column_stack([P, self._angles6(q)])

    def full_rates(
        self, q: Array, qd: Array, qdd: Array, closure: Closure, guess: Any = None
    ) -> tuple[Array, Array, Array]:
        """The six pose coordinates and their rates, each shape (n, 6) (m, rad, per s, per s²)."""
        if self.route(closure) == "closure":
            cp = self._closed(q, qd, qdd, closure, guess)
            return cp.q, cp.qd, cp.qdd
        pr = self.rates(q, qd, qdd, closure)
        return tuple(  # type: ignore[return-value]
            np.column_stack([x, self._angles6(y)])
            for x, y in ((pr.P, q), (pr.v_P, qd), (pr.a_P, qdd))
        )

    def rates(
        self, q: Array, qd: Array, qdd: Array, closure: Closure, guess: Any = None
    ) -> PoseRates:
        """The pose and its first and second time derivatives.

        On the ``"paper"`` and ``"explicit"`` routes, the closure's held
        components of S_p, differentiated twice, give the dependent
        translations' rates exactly: v_P·e = −(ω × ζ_p)·e and
        a_P·e = −(ω̇ × ζ_p + ω × (ω × ζ_p))·e; on the ``"closure"`` route they
        come from the exact derivatives of the solved closure.

        Parameters
        ----------
        q, qd, qdd : ndarray, shape (n, dimension)
            The coordinates and their first and second time derivatives.
        closure : Closure
            The layout's constraints.
        guess : array_like, shape (6,) or (n, 6), optional
            Start of the closure route's Newton solve (R = I by default).

        Returns
        -------
        PoseRates
            Arrays with the sample axis first (ζ_p and its rates are views of
            arrays stored with the samples last, so that their rows are contiguous).
        """
        route = self.route(closure)
        if route == "paper" and allocation_kernels.compiled(q.shape[0]):  # bit for bit:
            a, b = self._angles
            R, omega, omega_dot = paper_rates(*(x[:, k] for x in (q, qd, qdd) for k in (a, b)))
        elif route == "paper":
            a, b = self._angles
            R = rotation(q[:, a], q[:, b])
            omega, omega_dot = angular_rates(q[:, b], qd[:, a], qd[:, b], qdd[:, a], qdd[:, b])
        elif route == "explicit":
            R = self.rotation(q)
            q6, qd6, qdd6 = (
                np.column_stack([np.zeros((x.shape[0], 3)), self._angles6(x)])
                for x in (q, qd, qdd)
            )
            omega, omega_dot = angular_velocity(q6, qd6), angular_acceleration(q6, qd6, qdd6)
        else:
            cp = self._closed(q, qd, qdd, closure, guess)
            R, omega, omega_dot = cp.R, cp.omega, cp.omega_dot
        zeta, zeta_d, zeta_dd = ring_rates(R, omega, omega_dot, closure.anchors)
        if route == "closure":
            P, v_P, a_P = cp.P, cp.v_P, cp.a_P
        else:
            # (n, 3) views of (3, n) arrays: the columns written below are contiguous
            P, v_P, a_P = (np.empty((3, q.shape[0])).T for _ in range(3))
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
Z_ALPHA_BETA = PoseCoordinates(_PAPER)
