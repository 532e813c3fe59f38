"""The optimal-control solver: the transcribed problem, solved by IPOPT from any guess."""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from allocation.linear import weighted_pinv_solve
from dynamics.limits import Limits
from dynamics.mechanism import Mechanism
from dynamics.newton_euler import inverse_dynamics
from dynamics.trajectory import Trajectory
from planner.casadi_model import CasadiModel
from planner.ocp.guess import InitialGuess, polynomial_guess_on, toppra_guess
from planner.ocp.interrupt import sigint_guard
from planner.ocp.problem import Objective, OcpOptions, OcpProblem, OcpStatus
from planner.ocp.result import OcpResult
from planner.ocp.spec import validate
from planner.ocp.transcription import F_SCALE, control_scale, transcribe
from planner.recheck import recheck_allocation
from posture_align.errors import ConfigError, InfeasibleError, PostureAlignError

__all__ = ["OcpSolver"]

log = logging.getLogger(__name__)
Array = NDArray[np.float64]

#: IPOPT return statuses accepted as a solution.
_SOLVED = {"Solve_Succeeded": "optimal", "Solved_To_Acceptable_Level": "acceptable"}
#: Phase durations allowed to the optimiser, s.
_T_BOUNDS = (1e-4, 1e5)


class OcpSolver:
    """The transcribed problem, built once and solved from any initial guess.

    Parameters
    ----------
    mech : Mechanism
        The machine.
    limits : Limits
        Strokes, joint velocity and acceleration limits, drive bounds and the
        internal-force bound.
    problem : OcpProblem
        What to plan.
    options : OcpOptions, optional
        How.

    Attributes
    ----------
    setup_time : float
        Wall time of building the NLP and its derivative functions, s.
    """

    def __init__(
        self,
        mech: Mechanism,
        limits: Limits,
        problem: OcpProblem,
        options: OcpOptions | None = None,
    ) -> None:
        start = time.perf_counter()
        self.mech, self.limits, self.problem = mech, limits, problem
        self.options = options or OcpOptions()
        self.spec = validate(mech, limits, problem, self.options)
        self.model = CasadiModel(
            mech,
            self.options.smoothing,
            friction=self.options.friction,
            friction_passes=self.options.friction_passes,
        )
        self._check_rest()
        self._polynomial = polynomial_guess_on(mech, limits, self.spec.guide, 201)
        transcription = transcribe(
            mech,
            limits,
            self.spec,
            self.options,
            self.model,
            self._phases(),
            control_scale(self.spec, self._polynomial),
        )
        self.layout = transcription.layout
        self._nlp = transcription.nlp
        self._nodes_fn = transcription.nodes
        self._solvers: dict[bool, Any] = {}
        self.setup_time = time.perf_counter() - start
        log.debug("ocp: %d constraints, built in %.3f s", self.layout.lbg.size, self.setup_time)

    def _phases(self) -> tuple[int, ...]:
        """Intervals per phase, in proportion to the phase durations of the polynomial guess."""
        intervals = self.options.nodes - 1
        P = self.spec.poses.shape[0] - 1
        if self.spec.fixed_path or P == 1:
            return (intervals,)
        if intervals < 2 * P:
            raise ConfigError(
                f"plan.nodes: {self.options.nodes} nodes are too few for {P} phases "
                f"(start, {P - 1} via poses, goal); expected at least {2 * P + 1}"
            )
        share = np.diff(self._via_times(self._polynomial))
        share = share / share.sum()
        counts = np.maximum(2, np.round(share * intervals)).astype(int)
        while counts.sum() > intervals:
            counts[np.argmax(counts)] -= 1
        while counts.sum() < intervals:
            counts[np.argmin(counts / share)] += 1
        return tuple(int(c) for c in counts)

    def _via_times(self, guess: InitialGuess) -> Array:
        """Times of start, vias and goal along a guess: the nearest samples, in order."""
        times = [0.0]
        k0 = 0
        for pose in self.spec.poses[1:-1]:
            k = k0 + int(np.argmin(np.linalg.norm(guess.q[k0:] - pose, axis=1)))
            times.append(float(guess.t[k] - guess.t[0]))
            k0 = k
        times.append(float(guess.t[-1] - guess.t[0]))
        out = np.array(times)
        if np.any(np.diff(out) <= 0.0):
            raise ConfigError("initial guess: it does not pass the via poses in order")
        return out

    def initial_point(self, guess: InitialGuess | None = None) -> Array:
        """The decision vector of a guess, interpolated on this problem's grid.

        Parameters
        ----------
        guess : InitialGuess, optional
            Default: the polynomial guess. A fixed-path problem needs ``s``,
            ``sd`` and ``sdd`` in the guess (else the polynomial one is used).

        Returns
        -------
        ndarray
            Node states, interval controls (q̈ at the interval's midpoint, or
            the jerk that joins the node accelerations), the force variables
            of the ``dc`` allocation of the smooth model (or the guess's f) and
            the phase durations.
        """
        spec, lay = self.spec, self.layout
        if guess is None or (spec.fixed_path and guess.sdd is None):
            guess = self._polynomial
        phases = lay.phases
        via_t = self._via_times(guess)
        t0 = guess.t - guess.t[0]
        T = np.diff(via_t)
        node_t = np.concatenate(
            [via_t[i] + T[i] * np.arange(n) / n for i, n in enumerate(phases)] + [via_t[-1:]]
        )
        mid_t = 0.5 * (node_t[:-1] + node_t[1:])

        def at(values: Any, times: Array) -> Array:
            v = np.asarray(values, float).reshape(t0.size, -1)
            return np.column_stack([np.interp(times, t0, v[:, c]) for c in range(v.shape[1])])

        states = (
            [guess.s, guess.sd, guess.sdd] if spec.fixed_path else [guess.q, guess.qd, guess.qdd]
        )
        order = lay.nx // lay.nu
        X = np.hstack([at(v, node_t) for v in states[:order]]).T
        if order == 2:
            U = at(states[2], mid_t).T
        else:
            U = (np.diff(at(states[2], node_t), axis=0) / np.diff(node_t)[:, None]).T
        X[:, 0], X[:, -1] = self._endpoint(0), self._endpoint(-1)
        f = None if guess.f is None else at(guess.f, node_t).T
        return lay.join(X, U, self._force_guess(X, U, f), T)

    def _endpoint(self, which: int) -> Array:
        """The state at rest at the start (0) or the goal (−1)."""
        out = np.zeros(self.layout.nx)
        if self.spec.fixed_path:
            out[0] = 0.0 if which == 0 else 1.0
        else:
            out[: self.layout.nu] = self.spec.poses[which]
        return out

    def _force_guess(self, X: Array, U: Array, f: Array | None) -> Array:
        """Force variables at the nodes, shape (nf, N + 1), from f (m, N + 1) N or dc."""
        N = self.layout.intervals
        m = self.model.m
        U_nodes = np.hstack([U, U[:, -1:]])
        q, qd, qdd = (
            np.array(a) for a in self._nodes_fn(X, U_nodes, np.zeros((self.layout.nf, N + 1)))[:3]
        )
        dyn = self.model.dynamics.map(N + 1)

        def blocks(out: Mapping[str, Any]) -> tuple[Array, Array, Array]:
            G = np.array(out["G"]).reshape(6, N + 1, m).transpose(1, 0, 2)  # (N+1, 6, m)
            return G, np.array(out["w"]).T, np.array(out["compliance"]).T

        if f is None:
            f = np.zeros((m, N + 1))
            for _ in range(2):  # dc, with the friction of the previous pass
                G, w, c = blocks(dyn(q=q, qd=qd, qdd=qdd, x=f))
                f = weighted_pinv_solve(G, w, 1.0 / c).T
        G, w, c = blocks(dyn(q=q, qd=qd, qdd=qdd, x=f))
        if self.spec.allocation == "free":
            alloc = f / F_SCALE
        else:
            k = (
                self.model.reference_compliance / c
                if self.spec.allocation == "dc"
                else np.ones_like(c)
            )
            GK = G * k[:, None, :]
            lam = np.linalg.solve(GK @ np.swapaxes(G, 1, 2), w[..., None])[..., 0]
            f = np.einsum("nrm,nr->mn", GK, lam).astype(float)
            alloc = np.asarray(lam.T / F_SCALE, dtype=float)
        if self.spec.allocation == "mp":
            return alloc
        Gf = np.einsum("nrm,mn->nr", G, f)
        mu = np.linalg.solve(G @ np.swapaxes(G, 1, 2), Gf[..., None])[..., 0]
        return np.vstack([alloc, mu.T / F_SCALE])

    def bounds(self) -> tuple[Array, Array]:
        """lbx, ubx: rest at the ends, the poses at the phase boundaries, s ∈ [0, 1], ṡ ≥ 0."""
        spec, lay = self.spec, self.layout
        N = lay.intervals
        X_lo = np.full((lay.nx, N + 1), -np.inf)
        X_hi = np.full((lay.nx, N + 1), np.inf)
        if spec.fixed_path:
            X_lo[0], X_hi[0] = 0.0, 1.0
            X_lo[1] = 0.0
        X_lo[:, 0] = X_hi[:, 0] = self._endpoint(0)
        X_lo[:, N] = X_hi[:, N] = self._endpoint(-1)
        for i, k in enumerate(np.cumsum(lay.phases)[:-1]):
            X_lo[: lay.nu, k] = X_hi[: lay.nu, k] = spec.poses[i + 1]
        U_inf = np.full((lay.nu, N), np.inf)
        F_inf = np.full((lay.nf, N + 1), np.inf)
        T_lo = np.full(len(lay.phases), _T_BOUNDS[0])
        T_hi = np.full(len(lay.phases), _T_BOUNDS[1])
        if spec.objective is Objective.EFFORT and len(lay.phases) == 1:
            assert spec.duration is not None
            T_lo[:] = T_hi[:] = spec.duration
        return lay.join(X_lo, -U_inf, -F_inf, T_lo), lay.join(X_hi, U_inf, F_inf, T_hi)

    def _weights(self) -> Array:
        """Weights of time, effort and energy in the objective J."""
        w, kind = self.spec.weights, self.spec.objective
        if kind is Objective.TIME:
            return np.array([1.0, 0.0, 0.0])
        if kind is Objective.EFFORT:
            return np.array([0.0, 1.0, 0.0])
        if kind is Objective.TIME_EFFORT:
            return np.array([w["time"], w["effort"], 0.0])
        return np.array([w["time"], 0.0, w["energy"]])

    def solve(self, guess: InitialGuess | None = None) -> OcpResult:
        """Solve from a guess.

        Parameters
        ----------
        guess : InitialGuess, optional
            The motion to start from; default per ``options.warm_start``:
            TOPPRA on the straight (or fixed) path, else the polynomial guess.

        Returns
        -------
        OcpResult
            Without the re-check (see :func:`~planner.ocp.result.evaluate_plan`,
            or :func:`~planner.ocp.solve.solve_ocp`).

        Raises
        ------
        InfeasibleError
            If IPOPT does not report success; the message gives its status and
            the largest constraint violation at the last iterate, by name and node.
        KeyboardInterrupt
            If a SIGINT (Ctrl-C) arrived during the solve (IPOPT, stopped by it,
            would report ``NonIpopt_Exception_Thrown``).
        """
        if guess is None and self.options.warm_start != "polynomial":
            guess = self._toppra_guess()
        if guess is not None and self.spec.fixed_path and guess.sdd is None:
            log.info("ocp: the guess has no path parameter; using the polynomial guess")
            guess = None
        warm = guess is not None and guess.source != "polynomial"
        fastest = float(guess.t[-1] - guess.t[0]) if guess is not None and (
            guess.source == "toppra"
        ) else None
        if warm and self.options.guess_slowdown > 0.0:
            assert guess is not None
            guess = guess.slowed(1.0 + self.options.guess_slowdown)
        x0 = self.initial_point(guess)
        source = guess.source if guess is not None else "polynomial"
        lbx, ubx = self.bounds()
        x0 = np.clip(x0, lbx, ubx)
        weights = self._weights()
        J0 = float(self._nlp.objective(x0, np.r_[1.0, weights, 0.0]))
        p = np.r_[1.0 / J0 if J0 > 0.0 else 1.0, weights, self.options.regularization]
        solver = self._ipopt(warm)
        start = time.perf_counter()
        with sigint_guard():  # a Ctrl-C stops IPOPT with NonIpopt_Exception_Thrown: re-raised
            sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=self.layout.lbg, ubg=self.layout.ubg)
        wall = time.perf_counter() - start
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        iterations = int(stats.get("iter_count", -1))
        x = np.array(sol["x"]).ravel()
        if status not in _SOLVED:
            g = np.array(sol["g"]).ravel()
            raise InfeasibleError(
                f"plan (ocp): IPOPT stopped with status {status} after {iterations} iterations "
                f"({wall:.2f} s); {self._worst_violation(x, g)}{self._too_short(fastest)}"
            )
        log.info("ocp: %s in %d iterations, %.3f s (guess: %s)", status, iterations, wall, source)
        timing = {
            key[len("t_wall_") :]: float(value)
            for key, value in stats.items()
            if key.startswith("t_wall_nlp") and float(value) > 0.0
        }
        timing["total"] = wall
        return self._result(x, status, iterations, timing, source, weights)

    def _too_short(self, fastest: float | None) -> str:
        """A clause when a fixed ``plan.duration`` is shorter than TOPPRA's fastest motion."""
        fixed = self.problem.duration
        if fastest is None or fixed is None or not fixed < fastest:
            return ""
        where = (
            "along the path"
            if self.spec.fixed_path
            else "along the spline through the poses" if self.problem.via else
            "along the straight path"
        )
        return (
            f"; plan.duration = {fixed:.6g} s is shorter than TOPPRA's fastest motion {where} "
            f"within the limits ({fastest:.6g} s): expected "
            + ("at least that" if self.spec.fixed_path else "about that or longer (a curved "
               "motion may be a little faster than the straight one)")
        )

    def _toppra_guess(self) -> InitialGuess | None:
        """TOPPRA's motion on the straight (or fixed) path, None when it cannot give one."""
        try:
            return toppra_guess(
                self.mech,
                self.limits,
                self.problem,
                self.options.toppra_grid or self.options.nodes,
            )
        except PostureAlignError as error:
            if self.options.warm_start == "toppra":
                raise
            log.info("ocp: no TOPPRA guess (%s); using the polynomial guess", error)
            return None

    def _worst_violation(self, x: Array, g: Array) -> str:
        """What blocks, in words: the worst violations at the last iterate and the active limits.

        When IPOPT gives up on feasibility, its last iterate holds the limits
        (inequalities) and violates equations; the limits at their bounds there
        are the ones that block.
        """
        lay = self.layout
        with np.errstate(invalid="ignore"):
            excess = np.maximum(lay.lbg - g, g - lay.ubg)
        excess = np.where(np.isfinite(excess), excess, -np.inf)
        times = np.concatenate([[0.0], np.cumsum(lay.steps(lay.split(x)[3]))])
        equation = lay.lbg == lay.ubg
        parts = []
        for kind, mask in (("limit", ~equation), ("equation", equation)):
            masked = np.where(mask, excess, -np.inf)
            k = int(np.argmax(masked))
            if masked[k] <= 1e-6:
                continue
            node = int(lay.row_nodes[k])
            bound = lay.ubg[k] if g[k] > lay.ubg[k] else lay.lbg[k]
            parts.append(
                f"largest {kind} violation {lay.row_names[k]} at node {node} "
                f"(t = {times[min(node, lay.intervals)]:.4g} s): {g[k] * lay.row_scale[k]:.6g} "
                f"against {bound * lay.row_scale[k]:.6g}"
            )
        active = ~equation & (excess > -1e-6)
        if np.any(active):
            names, counts = np.unique(
                [lay.row_names[k].split(" (")[0] for k in np.flatnonzero(active)],
                return_counts=True,
            )
            order = np.argsort(-counts)[:4]
            parts.append(
                "limits at their bounds (what blocks): "
                + ", ".join(f"{names[i]} at {counts[i]} nodes" for i in order)
            )
        if not parts:
            return "no constraint is violated at the last iterate (it stopped short of optimal)"
        return "at the last iterate, " + "; ".join(parts)

    def _ipopt(self, warm: bool) -> Any:
        """IPOPT on the structured NLP: the cold settings, or those for a near-optimal guess."""
        if warm not in self._solvers:
            opts = self.options
            ipopt: dict[str, Any] = {
                "print_level": 0,
                "sb": "yes",
                "tol": opts.tol,
                "max_iter": opts.max_iter,
                "mu_strategy": "adaptive",
                "mumps_pivot_order": 0,  # AMD: 3-5x faster factorisations here than the default
            }
            if warm:
                ipopt.update(opts.warm_ipopt)
            ipopt.update(opts.ipopt)
            nlp = self._nlp
            problem: dict[str, Any] = {"x": nlp.x, "p": nlp.p, "f": nlp.f, "g": nlp.g}
            settings: dict[str, Any] = {
                "ipopt": ipopt,
                "print_time": False,
                "error_on_fail": False,
                "grad_f": nlp.grad_f,
                "jac_g": nlp.jac_g,
                "hess_lag": nlp.hess_lag,
            }
            self._solvers[warm] = ca.nlpsol("ocp", "ipopt", problem, settings)
        return self._solvers[warm]

    def _check_rest(self) -> None:
        """Refuse a problem whose start or goal cannot be held at rest within the limits."""
        spec, lim = self.spec, self.limits
        poses = spec.poses[[0, -1]]
        zeros = np.zeros_like(poses)
        traj = Trajectory.from_arrays(
            [0.0, 1.0], poses, zeros, zeros, "plan", self.mech.coordinates
        )
        method, options = recheck_allocation(spec.allocation, lim, redundancy=self.mech.redundancy)
        res = inverse_dynamics(self.mech, traj, method, options)
        tol = 1e-9 * np.max(np.abs(lim.drive))
        for k, which in enumerate(("start", "goal")):
            low = lim.drive[:, 0] - res.drive[k]
            high = res.drive[k] - lim.drive[:, 1]
            j = int(np.argmax(np.maximum(low, high)))
            where = f"the platform cannot be held at rest at the {which} pose {poses[k].tolist()}"
            if max(low[j], high[j]) > tol:
                name = self.mech.actuator_names[j]
                raise InfeasibleError(
                    f"plan: {where}: drive {name} = {res.drive[k, j]:.6g} N is outside "
                    f"[{lim.drive[j, 0]:g}, {lim.drive[j, 1]:g}] N with the {method} allocation "
                    f"(see limits.drive.{name})",
                    limit=f"limits.drive.{name}",
                )
            if res.internal_force[k] > lim.internal_force * (1 + 1e-9):
                raise InfeasibleError(
                    f"plan: {where}: the {method} allocation needs an internal force of "
                    f"{res.internal_force[k]:.6g} N > limits.internal_force = "
                    f"{lim.internal_force:g} N",
                    limit="limits.internal_force",
                )

    def _result(
        self,
        x: Array,
        status: str,
        iterations: int,
        timing: dict[str, float],
        source: str,
        weights: Array,
    ) -> OcpResult:
        spec = self.spec
        X, U, F, T = self.layout.split(x)
        h = self.layout.steps(T)
        U_nodes = np.hstack([U, U[:, -1:]])
        q, qd, qdd, _, f, drive, fint2, v_act = (
            np.array(a).T for a in self._nodes_fn(X, U_nodes, F)
        )

        def trapezoid(y: Array) -> float:
            return float(np.sum(h * 0.5 * (y[:-1] + y[1:])))

        T_total = float(np.sum(T))
        effort = trapezoid(np.sum(drive**2, axis=1))
        width = self.options.energy_width
        energy = trapezoid(np.sum(np.sqrt((drive * v_act) ** 2 + width**2) - width, axis=1))
        return OcpResult(
            t=np.concatenate([[0.0], np.cumsum(h)]),
            q=q,
            qd=qd,
            qdd=qdd,
            f=f,
            drive=drive,
            internal_force=np.sqrt(np.maximum(fint2[:, 0], 0.0)),
            T=T_total,
            phase_durations=np.asarray(T, float),
            states=X.T.copy(),
            controls=U.T.copy(),
            control=spec.control,
            allocation=spec.allocation,
            objective=spec.objective,
            objective_value=float(np.dot(weights, [T_total, effort, energy])),
            effort=effort,
            energy=energy,
            status=OcpStatus(_SOLVED[status]),
            ipopt_status=status,
            iterations=iterations,
            solve_time=timing["total"],
            setup_time=self.setup_time,
            timing=timing,
            guess=source,
            path=spec.path,
            jerk_limits=spec.jerk,
            coordinates=self.mech.coordinates,
        )
