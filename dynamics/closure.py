"""The pose of any layout from its closure, numerically and batched (MODEL.md §8).

A pose is always six coordinates q = (x, y, z, α, β, γ): P = (x, y, z) the
position of O_t in the global frame and R = Rz(γ) Ry(β) Rx(α). A direction e
that positioner p's stack lacks is a constraint

    c_k(q) = (P + R λ_p − O_p)·e = 0 .

With c independent constraints the platform has 6 − c degrees of freedom.
:class:`Closure` holds the constraints and their derivatives;
:class:`ClosedCoordinates` is a validated choice of independent coordinates
and solves for the dependent ones by batched Newton to round-off, then
differentiates exactly:

    J_d q̇_d = −J_i q̇_i ,    J_d q̈_d = −J_i q̈_i − (q̇ᵀ H_k q̇)_k .

Nothing here depends on the mechanism: a layout passes plain arrays in.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from posture_align.errors import ConfigError, UnreachablePoseError

__all__ = [
    "FULL",
    "MAX_ITERATIONS",
    "PREFERENCE",
    "ClosedCoordinates",
    "ClosedPose",
    "Closure",
    "angular_acceleration",
    "angular_velocity",
    "rotation",
]

Array = NDArray[np.float64]

#: The six pose coordinates, in the column order of q6: x, y, z (m), α, β, γ (rad).
FULL = ("x", "y", "z", "alpha", "beta", "gamma")
#: Order in which a default choice keeps coordinates independent: the paper's
#: (z, α, β) first, then x, y, γ.
PREFERENCE = ("z", "alpha", "beta", "x", "y", "gamma")
#: Newton iterations at most; from a guess within a few tenths of a radian the
#: error squares each step, so 5–6 reach round-off.
MAX_ITERATIONS = 12
#: Closure residual accepted as round-off, m, per metre of the layout's size.
RESIDUAL_TOLERANCE = 1e-13
#: Relative singular value below which a Jacobian counts as rank deficient.
RANK_TOLERANCE = 1e-9

_AXES = "xyz"


def rotation(alpha: ArrayLike, beta: ArrayLike, gamma: ArrayLike) -> Array:
    """R = Rz(γ) Ry(β) Rx(α), from the platform frame to the global frame.

    Parameters
    ----------
    alpha, beta, gamma : array_like, shape (n,)
        α, β, γ, rad.

    Returns
    -------
    ndarray, shape (n, 3, 3)
    """
    a, b, g = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (alpha, beta, gamma)))
    ca, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    R = np.empty(a.shape + (3, 3))
    R[..., 0, 0], R[..., 1, 0], R[..., 2, 0] = cg * cb, sg * cb, -sb
    R[..., 0, 1] = cg * sb * sa - sg * ca
    R[..., 1, 1] = sg * sb * sa + cg * ca
    R[..., 0, 2] = cg * sb * ca + sg * sa
    R[..., 1, 2] = sg * sb * ca - cg * sa
    R[..., 2, 1], R[..., 2, 2] = cb * sa, cb * ca
    return R


def _rate_matrix(q6: Array) -> Array:
    """W with ω = W θ̇, shape (n, 3, 3): columns Rz Ry x̂, Rz ŷ, ẑ, so ∂(R λ)/∂θ_a = W_a × R λ."""
    b, g = q6[:, 4], q6[:, 5]
    cb, sb, cg, sg = np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    W = np.zeros((q6.shape[0], 3, 3))
    W[:, 0, 0], W[:, 1, 0], W[:, 2, 0] = cg * cb, sg * cb, -sb
    W[:, 0, 1], W[:, 1, 1] = -sg, cg
    W[:, 2, 2] = 1.0
    return W


def angular_velocity(q6: Array, qd6: Array) -> Array:
    """ω = γ̇ ẑ + β̇ Rz(γ) ŷ + α̇ Rz(γ) Ry(β) x̂, global frame (MODEL.md §8).

    Parameters
    ----------
    q6, qd6 : ndarray, shape (n, 6)
        Poses (m, rad) and their rates (m/s, rad/s).

    Returns
    -------
    ndarray, shape (n, 3)
        rad/s.
    """
    return (_rate_matrix(q6) @ qd6[:, 3:, None])[..., 0]


def angular_acceleration(q6: Array, qd6: Array, qdd6: Array) -> Array:
    """ω̇, the exact time derivative of :func:`angular_velocity`.

    Parameters
    ----------
    q6, qd6, qdd6 : ndarray, shape (n, 6)
        Poses (m, rad), rates (m/s, rad/s), accelerations (m/s², rad/s²).

    Returns
    -------
    ndarray, shape (n, 3)
        rad/s².
    """
    W = _rate_matrix(q6)
    ad, bd, gd = qd6[:, 3:4], qd6[:, 4:5], qd6[:, 5:6]
    wa, wb, wz = W[:, :, 0], W[:, :, 1], W[:, :, 2]
    # Ẇ θ̇: ẇ_α = (γ̇ ẑ + β̇ w_β) × w_α, ẇ_β = γ̇ ẑ × w_β, ẇ_γ = 0.
    Wd_td = ad * _cross(gd * wz + bd * wb, wa) + bd * gd * _cross(wz, wb)
    return (W @ qdd6[:, 3:, None])[..., 0] + Wd_td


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
        (positioner position p, global axis e ∈ {0, 1, 2}) of every constraint
        c_k = (P + R λ_p − O_p)·e = 0; the row order of every result.
    names : tuple of str, optional
        Positioner names for messages; by default ``"0"``, ``"1"``, ….

    Raises
    ------
    ConfigError
        On construction, for arrays of the wrong shape or not finite, a
        constraint naming an unknown positioner or axis, or a repeated one.
    """

    origins: Array
    anchors: Array
    held: tuple[tuple[int, int], ...]
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n_pos = np.shape(self.origins)[0] if np.ndim(self.origins) else 0
        for name in ("origins", "anchors"):
            arr = np.asarray(getattr(self, name), dtype=float)  # a read-only one is shared
            arr = arr.copy() if arr.flags.writeable else arr
            if arr.shape != (n_pos, 3) or not np.all(np.isfinite(arr)):
                raise ConfigError(
                    f"closure.{name}: expected finite numbers of shape ({n_pos}, 3), "
                    f"got shape {arr.shape}"
                )
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        names = tuple(self.names) or tuple(str(p) for p in range(n_pos))
        if len(names) != n_pos:
            raise ConfigError(f"closure.names: expected {n_pos} names, got {len(names)}")
        object.__setattr__(self, "names", names)
        held = tuple((int(p), int(e)) for p, e in self.held)
        if len(set(held)) != len(held) or any(
            not (0 <= p < n_pos and 0 <= e < 3) for p, e in held
        ):
            raise ConfigError(
                f"closure.held: {held}; expected distinct pairs (positioner position in "
                f"0..{n_pos - 1}, global axis 0, 1 or 2)"
            )
        object.__setattr__(self, "held", held)

    @classmethod
    def from_stacks(
        cls,
        origins: ArrayLike,
        anchors: ArrayLike,
        stacks: Sequence[Sequence[str]],
        names: Sequence[str] = (),
    ) -> Closure:
        """The closure of a layout from its positioners' stacks.

        Parameters
        ----------
        origins, anchors : array_like, shape (n_pos, 3)
            O_p (global frame) and λ_p (platform frame), m.
        stacks : sequence of sequence of {"x", "y", "z"}
            The directions of each positioner's axes; every direction a stack
            lacks is a constraint.
        names : sequence of str, optional
            Positioner names for messages.
        """
        for p, stack in enumerate(stacks):
            if not set(stack) <= set(_AXES) or len(set(stack)) != len(stack):
                raise ConfigError(
                    f"closure.stacks[{p}]: {list(stack)}; expected distinct "
                    "directions among x, y, z"
                )
        held = [(p, e) for p, st in enumerate(stacks) for e, d in enumerate(_AXES) if d not in st]
        return cls(np.asarray(origins), np.asarray(anchors), tuple(held), tuple(names))

    @property
    def count(self) -> int:
        """Number c of constraints."""
        return len(self.held)

    @cached_property
    def _rows(self) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        pe = np.array(self.held, dtype=np.intp).reshape(-1, 2)
        return pe[:, 0], pe[:, 1]

    def label(self, k: int) -> str:
        """Constraint k in words: ``"positioner 1 along y"``."""
        p, e = self.held[k]
        return f"positioner {self.names[p]} along {_AXES[e]}"

    def _zeta(self, q6: Array) -> Array:
        """ζ_k = R λ_p of every constraint's positioner, shape (n, c, 3), m."""
        p, _ = self._rows
        R = rotation(q6[:, 3], q6[:, 4], q6[:, 5])
        return np.swapaxes(R @ self.anchors[p].T, 1, 2)

    def _held(self, v: Array) -> Array:
        """Component e_k of row k of ``v`` (n, c, 3), shape (n, c)."""
        return v[:, np.arange(self.count), self._rows[1]]

    def residual(self, q6: Array, zeta: Array | None = None) -> Array:
        """c_k(q) = (P + R λ_p − O_p)·e, shape (n, c), m, for poses ``q6`` (n, 6).

        ``zeta`` (n, c, 3), if given, is :meth:`_zeta` of ``q6``, reused.
        """
        p, e = self._rows
        zeta = self._zeta(q6) if zeta is None else zeta
        return q6[:, e] + self._held(zeta) - self.origins[p, e]

    def jacobian(self, q6: Array, zeta: Array | None = None) -> Array:
        """∂c_k/∂q, shape (n, c, 6), columns in :data:`FULL` order (1, or m/rad).

        Translations: e_k; angle θ_a: (W_a × ζ_k)·e_k, W_a the axis of θ̇_a in ω.
        """
        zeta = self._zeta(q6) if zeta is None else zeta
        W = _rate_matrix(q6)
        J = np.zeros((q6.shape[0], self.count, 6))
        J[:, np.arange(self.count), self._rows[1]] = 1.0
        for a in range(3):
            J[:, :, 3 + a] = self._held(_cross(W[:, None, :, a], zeta))
        return J

    def curvature(self, q6: Array, qd6: Array) -> Array:
        """q̇ᵀ H_k q̇, the velocity-product part of c̈_k, shape (n, c), m/s².

        From d²(R λ)/dt² = ω̇ × ζ + ω × (ω × ζ) with ω̇'s q̈-free part (Ẇ θ̇).
        """
        zeta = self._zeta(q6)
        w = angular_velocity(q6, qd6)[:, None, :]
        w0 = angular_acceleration(q6, qd6, np.zeros_like(qd6))[:, None, :]
        return self._held(_cross(w0, zeta) + _cross(w, _cross(w, zeta)))

    @cached_property
    def reference_jacobian(self) -> Array:
        """The constraint Jacobian at R = I (it does not depend on P), shape (c, 6)."""
        return self.jacobian(np.zeros((1, 6)))[0]

    @cached_property
    def rank(self) -> int:
        """Rank of the constraint Jacobian at the reference pose R = I."""
        return _rank(self.reference_jacobian)

    @property
    def degrees_of_freedom(self) -> int:
        """6 − rank: the number of independent coordinates."""
        return 6 - self.rank

    def redundant(self) -> tuple[int, ...]:
        """Rows that depend on the rows before them at the reference pose."""
        J = self.reference_jacobian
        kept: list[int] = []
        for k in range(self.count):
            kept += [k] if _rank(J[kept + [k]]) == len(kept) + 1 else []
        return tuple(k for k in range(self.count) if k not in kept)

    def split(
        self, independent: Sequence[str] | None = None
    ) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """Validate a choice of independent coordinates and give the dependent ones.

        Parameters
        ----------
        independent : sequence of str, optional
            Names among :data:`FULL`, as many as the degrees of freedom. By
            default, the first admissible choice in :data:`PREFERENCE` order
            (the paper's machine: z, alpha, beta).

        Returns
        -------
        independent, dependent : tuple of str
            The independent coordinates (as given, or in :data:`FULL` order by
            default) and the dependent ones in :data:`FULL` order.

        Raises
        ------
        ConfigError
            For dependent constraints (naming the redundant ones), unknown or
            repeated names, the wrong number of them, or a choice whose J_d is
            singular (naming the coordinates the closure ties and those it
            leaves undetermined).
        """
        redundant = self.redundant()
        if redundant:
            raise ConfigError(
                "closure: the constraints are dependent at R = I: "
                f"{', '.join(self.label(k) for k in redundant)} repeat(s) what the others "
                f"hold; expected {self.count} independent constraints (rank {self.rank})"
            )
        dof = self.degrees_of_freedom
        if independent is None:
            for choice in itertools.combinations(PREFERENCE, dof):
                if self._singular(choice) is None:
                    return _ordered(choice), _ordered(set(FULL) - set(choice))
            raise ConfigError("closure: no choice of independent coordinates is admissible")
        names = tuple(independent)
        unknown = [n for n in names if n not in FULL]
        if unknown or len(set(names)) != len(names):
            raise ConfigError(
                f"coordinates: {' '.join(names)}; expected distinct names among {' '.join(FULL)}"
            )
        if len(names) != dof:
            raise ConfigError(
                f"coordinates: {' '.join(names)} are {len(names)}; the closure leaves "
                f"{dof} degrees of freedom (6 − {self.rank} constraints), expected {dof} names"
            )
        cause = self._singular(names)
        if cause is not None:
            raise ConfigError(f"coordinates: {' '.join(names)}: {cause}")
        return names, _ordered(set(FULL) - set(names))

    def _singular(self, independent: Sequence[str]) -> str | None:
        """Why J_d is singular at R = I for this choice, or None when it is not."""
        dep = [FULL.index(n) for n in FULL if n not in independent]
        ind = [FULL.index(n) for n in independent]
        J = self.reference_jacobian
        if not dep:
            return None
        U, s, Vt = np.linalg.svd(J[:, dep])
        scale = max(float(np.abs(J).max()), 1.0)
        if s[-1] > RANK_TOLERANCE * scale:
            return None
        free = [FULL[dep[j]] for j in np.flatnonzero(np.abs(Vt[-1]) > RANK_TOLERANCE)]
        tie = U[:, -1] @ J[:, ind]
        tied = [FULL[ind[j]] for j in np.flatnonzero(np.abs(tie) > RANK_TOLERANCE * scale)]
        return (
            f"J_d of the dependent {' '.join(FULL[j] for j in dep)} is singular: the closure "
            f"ties {' '.join(tied) or 'nothing'} among the independent ones and leaves "
            f"{' '.join(free)} undetermined; expected a choice the closure fixes"
        )


def _cross(a: Array, b: Array) -> Array:
    """Cross product over the last axis (length 3), broadcast."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _rank(J: Array) -> int:
    """Numerical rank with :data:`RANK_TOLERANCE` relative to max(1, largest entry)."""
    s = np.linalg.svd(J, compute_uv=False) if J.size else np.zeros(0)
    return int(np.sum(s > RANK_TOLERANCE * max(float(np.abs(J).max(initial=0.0)), 1.0)))


def _ordered(names: Sequence[str] | set[str]) -> tuple[str, ...]:
    """Names in :data:`FULL` order."""
    return tuple(n for n in FULL if n in names)


@dataclass(frozen=True, eq=False)
class ClosedPose:
    """The full pose and its rates, solved from the independent coordinates.

    Attributes
    ----------
    q, qd, qdd : ndarray, shape (n, 6)
        (x, y, z, α, β, γ) and their first and second time derivatives;
        m, rad and per s, per s².
    residual : ndarray, shape (n, c)
        The closure residual c_k at ``q``, m.
    iterations : int
        Newton iterations taken (0 for a machine without constraint).
    P, v_P, a_P : ndarray, shape (n, 3)
        O_t in the global frame (m), its velocity (m/s) and acceleration (m/s²).
    """

    q: Array
    qd: Array
    qdd: Array
    residual: Array
    iterations: int

    P: Array = field(init=False)
    v_P: Array = field(init=False)
    a_P: Array = field(init=False)

    def __post_init__(self) -> None:
        for name, arr in (("P", self.q), ("v_P", self.qd), ("a_P", self.qdd)):
            object.__setattr__(self, name, arr[:, :3])

    @cached_property
    def R(self) -> Array:
        """Rotation from the platform frame to the global frame, shape (n, 3, 3)."""
        return rotation(self.q[:, 3], self.q[:, 4], self.q[:, 5])

    @cached_property
    def omega(self) -> Array:
        """Angular velocity, global frame, shape (n, 3), rad/s."""
        return angular_velocity(self.q, self.qd)

    @cached_property
    def omega_dot(self) -> Array:
        """Angular acceleration, global frame, shape (n, 3), rad/s²."""
        return angular_acceleration(self.q, self.qd, self.qdd)


@dataclass(frozen=True, eq=False)
class ClosedCoordinates:
    """A validated choice of independent coordinates on a closure, and the solve.

    Attributes
    ----------
    closure : Closure
        The layout's constraints.
    names : tuple of str
        The independent coordinates, the column order of ``q``; given, or
        (``None``) the default of :meth:`Closure.split`.
    dependent : tuple of str
        The others, in :data:`FULL` order (set on construction).

    Raises
    ------
    ConfigError
        On construction, as :meth:`Closure.split`.
    """

    closure: Closure
    names: tuple[str, ...] | None = None
    dependent: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        names, dependent = self.closure.split(self.names)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "dependent", dependent)

    @property
    def dimension(self) -> int:
        """Number of independent coordinates."""
        return len(self.names or ())

    @cached_property
    def _columns(self) -> tuple[list[int], list[int]]:
        return [FULL.index(n) for n in self.names or ()], [FULL.index(n) for n in self.dependent]

    def _check(self, value: ArrayLike, name: str, n: int | None) -> Array:
        arr = np.asarray(value, dtype=float)
        k = self.dimension
        if arr.ndim != 2 or arr.shape[1] != k or arr.shape[0] != (n or arr.shape[0]):
            raise ConfigError(
                f"{name}: expected finite numbers of shape ({n or 'n'}, {k}) for "
                f"{' '.join(self.names or ())}, got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"{name}: expected finite numbers, got {arr[~np.isfinite(arr)][0]}")
        return arr

    def solve(
        self,
        q: ArrayLike,
        qd: ArrayLike | None = None,
        qdd: ArrayLike | None = None,
        guess: ArrayLike | None = None,
    ) -> ClosedPose:
        """The full pose from the independent coordinates, with exact rates.

        Parameters
        ----------
        q : array_like, shape (n, k)
            The independent coordinates in :attr:`names` order, m and rad.
        qd, qdd : array_like, shape (n, k), optional
            Their first and second time derivatives; zero by default.
        guess : array_like, shape (6,) or (n, 6), optional
            Starting full pose for Newton (only its dependent entries are
            used); zero by default (R = I).

        Returns
        -------
        ClosedPose

        Raises
        ------
        ConfigError
            For arrays of the wrong shape or not finite; UnreachablePoseError
            (bad input, like a stroke) for a sample the closure cannot reach
            (Newton stalls or J_d is singular), naming it and its residual.
        """
        qi = self._check(q, "q", None)
        n = qi.shape[0]
        qdi = np.zeros_like(qi) if qd is None else self._check(qd, "qd", n)
        qddi = np.zeros_like(qi) if qdd is None else self._check(qdd, "qdd", n)
        ind, dep = self._columns
        q6 = np.zeros((n, 6))
        if guess is not None:
            g = np.asarray(guess, dtype=float)
            if g.shape not in ((6,), (n, 6)) or not np.all(np.isfinite(g)):
                raise ConfigError(f"guess: expected finite numbers of shape (6,) or ({n}, 6)")
            q6[:] = g
        q6[:, ind] = qi
        qd6, qdd6 = np.zeros((n, 6)), np.zeros((n, 6))
        qd6[:, ind], qdd6[:, ind] = qdi, qddi
        c = self.closure
        if c.count == 0:  # 6 DOF: nothing to solve
            return ClosedPose(q6, qd6, qdd6, np.zeros((n, 0)), 0)
        iterations = self._newton(q6)
        J = c.jacobian(q6)
        Jd, Ji = J[:, :, dep], J[:, :, ind]
        self._refuse_singular(Jd, c.residual(q6), np.arange(n))
        rhs = -(Ji @ qdi[..., None])[..., 0]
        qd6[:, dep] = np.linalg.solve(Jd, rhs[..., None])[..., 0]
        rhs = -(Ji @ qddi[..., None])[..., 0] - c.curvature(q6, qd6)
        qdd6[:, dep] = np.linalg.solve(Jd, rhs[..., None])[..., 0]
        return ClosedPose(q6, qd6, qdd6, c.residual(q6), iterations)

    def _refuse_singular(self, Jd: Array, r: Array, samples: NDArray[np.intp]) -> None:
        """Raise ConfigError for the first of ``samples`` whose J_d (m, c, c) is singular.

        Singular: |det J_d| at most :data:`RANK_TOLERANCE` × the product of its row norms.
        """
        hadamard = np.prod(np.linalg.norm(Jd, axis=2), axis=1)
        singular = ~(np.abs(np.linalg.det(Jd)) > RANK_TOLERANCE * hadamard)
        if singular.any():
            s = int(np.flatnonzero(singular)[0])
            raise UnreachablePoseError(
                f"q: sample {int(samples[s])} is a pose the closure cannot reach: J_d of "
                f"{' '.join(self.dependent)} is singular there (residual "
                f"{float(np.max(np.abs(r[s]))):.3g} m)",
                int(samples[s]),
            )

    def _newton(self, q6: Array) -> int:
        """Solve the dependent entries of ``q6`` (n, 6) in place; the iterations taken.

        A sample stops once its residual is below :data:`RESIDUAL_TOLERANCE` × the
        layout's size (m, at least 1) and either at
        round-off (1 % of it) or polished by one more step (the error squares).
        """
        _, dep = self._columns
        c = self.closure
        tol = RESIDUAL_TOLERANCE * max(1.0, np.abs(c.origins).max(), np.abs(c.anchors).max())
        active = np.arange(q6.shape[0])
        near = np.zeros(q6.shape[0], dtype=bool)
        with np.errstate(all="ignore"):
            for it in range(MAX_ITERATIONS + 1):
                qa = q6[active]
                zeta = c._zeta(qa)
                r = c.residual(qa, zeta)
                worst = np.max(np.abs(r), axis=1)
                keep = ~((worst <= tol) & (near[active] | (worst <= tol / 100)))  # NaN: keep
                near[active] |= worst <= tol
                if not keep.any():
                    return it
                if it == MAX_ITERATIONS:
                    break
                active, qa, r, zeta = active[keep], qa[keep], r[keep], zeta[keep]
                Jd = c.jacobian(qa, zeta)[:, :, dep]
                self._refuse_singular(Jd, r, active)
                q6[active[:, None], dep] = qa[:, dep] - np.linalg.solve(Jd, r[..., None])[..., 0]
        failed = keep & ~(worst <= tol)
        if not failed.any():
            return MAX_ITERATIONS
        bad, worst = active[failed], np.nan_to_num(worst[failed], nan=np.inf)
        s = int(np.argmin(bad))  # the first sample in time
        raise UnreachablePoseError(
            f"q: sample {int(bad[s])} (and {bad.size - 1} other(s)) is a pose the closure cannot "
            f"reach: residual {worst[s]:.3g} m after {MAX_ITERATIONS} Newton iterations; "
            f"expected ≤ {tol:.1g} m",
            int(bad[s]),
        )
