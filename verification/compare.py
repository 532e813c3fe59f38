"""The simulated machine against the model: drives, tracking and internal force.

The figures are those of the paper's Fig. 5 (largest driving-force difference
in N and %), the platform's tracking error against the machine's design
accuracy, and the internal force that develops in simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from allocation.linear import internal_force_norm
from dynamics.newton_euler import InverseDynamicsResult
from verification.options import SimulationResult

Array = NDArray[np.float64]

#: Design accuracy of the machine: position (m) and orientation (rad).
DESIGN_POSITION_ACCURACY = 0.5e-3
DESIGN_ANGLE_ACCURACY = math.radians(0.5)
#: An actuator whose peak drive is below this share of the largest peak gets no %.
SMALL_DRIVE_SHARE = 0.01


class Accuracy(StrEnum):
    """The platform's tracking against the machine's design accuracy."""

    WITHIN = "within"
    EXCEEDED = "exceeded"


@dataclass(frozen=True)
class DriveDeviation:
    """How far one actuator's simulated force is from the model's.

    Attributes
    ----------
    actuator : str
        Name, e.g. ``"1z"``.
    max_abs : float
        Largest |simulated − model|, N.
    max_pct : float or None
        ``max_abs`` as a percentage of the actuator's peak |model drive|; None
        when that peak is below 1 % of the largest actuator's (an axis that
        carries almost nothing, such as 2x here: read it in N).
    rms : float
        Root mean square of the difference, N.
    p99 : float
        99th percentile of |simulated − model|, N: the largest difference
        without the few samples at steps of the planned acceleration (where a
        servo cannot follow an infinite jerk).
    t_max : float
        Time of the largest difference, s.
    peak : float
        Peak |model drive| of the actuator, N.
    """

    actuator: str
    max_abs: float
    max_pct: float | None
    rms: float
    p99: float
    t_max: float
    peak: float


def drive_deviations(
    t: Array, model: Array, other: Array, actuators: tuple[str, ...]
) -> tuple[DriveDeviation, ...]:
    """Per-actuator deviation of ``other`` from ``model``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Times, s.
    model, other : ndarray, shape (n, k)
        Driving forces, N, in ``actuators`` order.
    actuators : tuple of str
        The k names.

    Returns
    -------
    tuple of DriveDeviation
        One per actuator.
    """
    diff = other - model
    peak = np.abs(model).max(axis=0)
    largest = float(peak.max()) if peak.size else 0.0
    out = []
    for k, name in enumerate(actuators):
        i = int(np.argmax(np.abs(diff[:, k])))
        max_abs = float(abs(diff[i, k]))
        small = peak[k] < SMALL_DRIVE_SHARE * largest or peak[k] == 0.0
        out.append(
            DriveDeviation(
                actuator=name,
                max_abs=max_abs,
                max_pct=None if small else 100.0 * max_abs / float(peak[k]),
                rms=float(np.sqrt(np.mean(diff[:, k] ** 2))),
                p99=float(np.percentile(np.abs(diff[:, k]), 99)),
                t_max=float(t[i]),
                peak=float(peak[k]),
            )
        )
    return tuple(out)


def rotation_error(R_plan: Array, R_sim: Array) -> Array:
    """Angle of R_planᵀ R_sim, rad, shape (n,), from rotations of shape (n, 3, 3)."""
    from scipy.spatial.transform import Rotation

    rel = np.einsum("nji,njk->nik", R_plan, R_sim)
    return np.asarray(Rotation.from_matrix(rel).magnitude())


@dataclass(frozen=True)
class SimulationComparison:
    """The simulation against the model on the compared samples.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Compared sample times, s.
    model_drive, sim_drive : ndarray, shape (n, k)
        Model and simulated driving forces, N.
    actuators : tuple of str
        Actuator names.
    deviations : tuple of DriveDeviation
        Per actuator.
    position_error : ndarray, shape (n,)
        |O_t simulated − planned|, m.
    angle_error : ndarray, shape (n,)
        Angle between the simulated and the planned orientation, rad.
    internal_force_sim, internal_force_model : ndarray, shape (n,)
        ‖f_int‖ of the simulated and the model's spherical-joint forces, N.
    method : str
        The model's allocation.
    force_controlled : tuple of str
        Force-controlled actuators of the simulation.
    """

    t: Array
    model_drive: Array
    sim_drive: Array
    actuators: tuple[str, ...]
    deviations: tuple[DriveDeviation, ...]
    position_error: Array
    angle_error: Array
    internal_force_sim: Array
    internal_force_model: Array
    method: str
    force_controlled: tuple[str, ...]

    @property
    def accuracy(self) -> Accuracy:
        """Whether the platform stayed within 0.5 mm and 0.5° of the plan throughout."""
        within = (
            self.position_error.max() <= DESIGN_POSITION_ACCURACY
            and self.angle_error.max() <= DESIGN_ANGLE_ACCURACY
        )
        return Accuracy.WITHIN if within else Accuracy.EXCEEDED

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures of the comparison."""
        return {
            "method": self.method,
            "force_controlled": list(self.force_controlled),
            "samples": int(self.t.size),
            "window": [float(self.t[0]), float(self.t[-1])],
            "drives": {
                d.actuator: {
                    "max_abs_N": d.max_abs,
                    "max_pct": d.max_pct,
                    "rms_N": d.rms,
                    "p99_N": d.p99,
                    "t_max": d.t_max,
                    "peak_N": d.peak,
                    "controlled": "force" if d.actuator in self.force_controlled else "position",
                }
                for d in self.deviations
            },
            "tracking": {
                "max_position_error_mm": 1e3 * float(self.position_error.max()),
                "max_angle_error_deg": math.degrees(float(self.angle_error.max())),
                "design_accuracy_mm": 1e3 * DESIGN_POSITION_ACCURACY,
                "design_accuracy_deg": math.degrees(DESIGN_ANGLE_ACCURACY),
                "accuracy": str(self.accuracy),
            },
            "internal_force": {
                "sim_max_N": float(self.internal_force_sim.max()),
                "t_sim_max_s": float(self.t[np.argmax(self.internal_force_sim)]),
                "sim_p99_N": float(np.percentile(self.internal_force_sim, 99.0)),
                "model_max_N": float(self.internal_force_model.max()),
                "t_model_max_s": float(self.t[np.argmax(self.internal_force_model)]),
                "max_abs_difference_N": float(
                    np.abs(self.internal_force_sim - self.internal_force_model).max()
                ),
            },
        }


def simulated_components(sim: SimulationResult, model: InverseDynamicsResult) -> Array:
    """The simulated spherical-joint forces on the model's unknown components, shape (n, m)."""
    unknown = model.problem.unknown
    flat = sim.joint_force.reshape(sim.joint_force.shape[0], -1)
    return np.asarray(flat[:, unknown])


def compare_simulation(
    sim: SimulationResult, model: InverseDynamicsResult, exclude_start: float = 0.0
) -> SimulationComparison:
    """Compare a simulation with the model's inverse dynamics on the same samples.

    Parameters
    ----------
    sim : SimulationResult
        The simulated run.
    model : InverseDynamicsResult
        The model on the same trajectory (same sample times).
    exclude_start : float, optional
        Leave out the samples before ``t[0] + exclude_start``, s (a start-up
        transient).

    Returns
    -------
    SimulationComparison
        Deviations, tracking error and internal forces.
    """
    from posture_align.errors import ConfigError

    if sim.t.shape != model.t.shape or not np.allclose(sim.t, model.t, rtol=0, atol=1e-12):
        raise ConfigError("verify: the simulation and the model are not on the same samples")
    keep = sim.t >= sim.t[0] + exclude_start - 1e-12
    if keep.sum() < 2:
        raise ConfigError(
            f"verify.exclude_start: {exclude_start} s leaves {int(keep.sum())} samples of "
            f"[{sim.t[0]:.6g}, {sim.t[-1]:.6g}] s; expected at least 2"
        )
    f_sim = simulated_components(sim, model)
    int_sim = internal_force_norm(model.problem.matrix, f_sim)
    t = sim.t[keep]
    return SimulationComparison(
        t=t,
        model_drive=model.drive[keep],
        sim_drive=sim.drive[keep],
        actuators=sim.actuators,
        deviations=drive_deviations(t, model.drive[keep], sim.drive[keep], sim.actuators),
        position_error=np.linalg.norm(sim.position - model.platform.P, axis=1)[keep],
        angle_error=rotation_error(model.platform.R, sim.rotation)[keep],
        internal_force_sim=int_sim[keep],
        internal_force_model=model.internal_force[keep],
        method=model.method,
        force_controlled=sim.force_controlled,
    )


def step_change(coarse: SimulationResult, fine: SimulationResult) -> float:
    """Largest change of any simulated drive when the step is halved, N."""
    return float(np.abs(coarse.drive - fine.drive).max())
