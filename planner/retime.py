"""From path speeds at grid points to a time-stamped trajectory.

toppra's discrete model has a constant path acceleration u_i on each segment
[s_i, s_{i+1}], so ṡ² is linear in s there: x(s) = x_i + 2 u_i (s − s_i). In
time the segment lasts Δt_i = 2 Δs_i / (ṡ_i + ṡ_{i+1}) and

    s(τ) = s_i + ṡ_i τ + u_i τ² / 2 ,   ṡ(τ) = ṡ_i + u_i τ ,   s̈ = u_i .

u_i is recomputed from the grid speeds, u_i = (x_{i+1} − x_i) / (2 Δs_i), so
the pieces join exactly (toppra trims x_{i+1} by up to 0.01 % for numerical
safety, which this absorbs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dynamics.trajectory import Trajectory
from planner.path import Path
from posture_align.errors import InfeasibleError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Retimed:
    """A path parameterisation sampled in time.

    Attributes
    ----------
    t : ndarray, shape (k,)
        Time, s, strictly increasing from 0.
    s, sd, sdd : ndarray, shape (k,)
        s, ṡ (1/s) and s̈ (1/s²); s̈ is the acceleration of the segment a
        sample starts (the last sample takes the last segment's).
    grid_index : ndarray of int, shape (n,)
        Position in these arrays of each grid point.
    """

    t: Array
    s: Array
    sd: Array
    sdd: Array
    grid_index: NDArray[np.intp]

    @property
    def duration(self) -> float:
        """Motion time, s."""
        return float(self.t[-1])

    def trajectory(self, path: Path) -> Trajectory:
        """q(t), q̇ = q' ṡ, q̈ = q' s̈ + q'' ṡ² at the samples."""
        p = path.evaluate(self.s)
        qd = p.dq * self.sd[:, None]
        qdd = p.dq * self.sdd[:, None] + p.ddq * (self.sd**2)[:, None]
        return Trajectory.from_arrays(self.t, p.q, qd, qdd, "plan", path.coordinates)


def segment_accelerations(s: Array, x: Array) -> Array:
    """u_i = (x_{i+1} − x_i) / (2 Δs_i), shape (n − 1,), 1/s²."""
    return np.asarray(np.diff(x) / (2.0 * np.diff(s)))


def grid_times(s: Array, x: Array) -> Array:
    """Time at each grid point, shape (n,), s.

    Raises
    ------
    InfeasibleError
        If the path speed is zero at both ends of a segment (the motion would
        never get across it).
    """
    sd = np.sqrt(np.maximum(x, 0.0))
    both = sd[:-1] + sd[1:]
    stuck = both <= 0.0
    if stuck.any():
        k = int(np.flatnonzero(stuck)[0])
        raise InfeasibleError(
            f"the planned path speed is zero on [s = {s[k]:.6g}, {s[k + 1]:.6g}]: "
            "the limits allow no motion across it"
        )
    return np.concatenate([[0.0], np.cumsum(2.0 * np.diff(s) / both)])


def retime(s: Array, x: Array, density: int) -> Retimed:
    """Sample the constant-acceleration segments ``density`` times each.

    Parameters
    ----------
    s : ndarray, shape (n,)
        Grid, strictly increasing.
    x : ndarray, shape (n,)
        ṡ² at the grid, 1/s², ≥ 0.
    density : int
        Samples per segment (≥ 1); the grid points are among them.

    Returns
    -------
    Retimed
        (n − 1) · density + 1 samples.
    """
    x = np.maximum(x, 0.0)
    t_grid = grid_times(s, x)
    sd = np.sqrt(x)
    u = segment_accelerations(s, x)
    dt = np.diff(t_grid)
    frac = np.arange(density) / density
    tau = dt[:, None] * frac[None, :]
    ss = s[:-1, None] + sd[:-1, None] * tau + 0.5 * u[:, None] * tau**2
    sds = sd[:-1, None] + u[:, None] * tau
    ts = t_grid[:-1, None] + tau
    n = s.size
    return Retimed(
        t=np.concatenate([ts.ravel(), t_grid[-1:]]),
        s=np.clip(np.concatenate([ss.ravel(), s[-1:]]), s[0], s[-1]),
        sd=np.maximum(np.concatenate([sds.ravel(), sd[-1:]]), 0.0),
        sdd=np.concatenate([np.repeat(u, density), u[-1:]]),
        grid_index=np.arange(n, dtype=np.intp) * density,
    )


__all__ = ["Retimed", "grid_times", "retime", "segment_accelerations"]
