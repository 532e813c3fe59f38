"""Independent physics checks on the machines other than ``wang2023``.

The machines are the presets ``3ppps`` and ``4ppps`` (on motions written
here, in all six coordinates) and the example layouts of studies/examples,
``3ppps.toml``, ``4dof.toml`` (y and γ from closure) and
``wang2023_layout.toml`` (x, y, γ from closure, passive carriages), each on
its own ``[trajectory]`` formulas.

Every reference is computed here by a path of its own, not by the code under
test: the rotation Rz(γ) Ry(β) Rx(α), the angular velocity
ω = γ̇ ẑ + β̇ Rz ŷ + α̇ Rz Ry x̂ and its derivative, the spherical joints and the
joints (d = (S − O)·n), the carriages' motion from the stacks, the platform's
Newton–Euler equations about its centre of mass, the transmitted force and
drive of every axis, the energy of the platform and the carriages, and the
deformation-compatibility system of the rods (compliances from the rods'
data, solved with numpy). The only input taken from the code is the six pose
coordinates and their rates (``PoseCoordinates.full_rates``), and those are
checked against central differences first.

With friction on, the drives' power less the friction's (every axis, in the
direction of motion) is the energy's rate; and the drives of the layout with
elastoplastic passive carriages converge at first order (backward Euler) as
the sample step halves.

Tolerances: quantities compared at round-off get a bound from the size of
the quantity times a few hundred ulps; derivative checks get the order of
their discretisation (central differences are O(h²): the error must fall by
4 when h halves, and the Richardson combination must remove it; the
trapezoidal integral of the power is O(h²) likewise).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

import posture_align as pa
from dynamics.kinematics import joint_state, platform_state
from dynamics.limits import Limits
from dynamics.mechanism import Mechanism, without_friction
from dynamics.newton_euler import InverseDynamicsResult, inverse_dynamics
from dynamics.presets import preset
from dynamics.trajectory import Trajectory, trajectory_from_expressions

Array = NDArray[np.float64]

EXAMPLES = Path(__file__).resolve().parents[2] / "studies" / "examples"
XYZ = "xyz"

#: Motions of the presets, one formula of t per coordinate (m, rad): several
#: frequencies, every coordinate moving, so that every term of the kinematics acts.
PRESET_MOTIONS: dict[str, dict[str, str]] = {
    "3ppps": {
        "x": "0.02*sin(0.9*t) + 0.004*cos(2.1*t)",
        "y": "0.015*sin(1.3*t + 0.4)",
        "z": "1.2 + 0.03*sin(1.1*t) + 0.01*cos(1.7*t)",
        "alpha": "0.02*sin(0.7*t + 0.3)",
        "beta": "-0.015*sin(1.2*t)",
        "gamma": "0.01*sin(1.5*t + 1.0)",
    },
    "4ppps": {
        "x": "-2.205 + 0.02*sin(0.8*t + 0.2)",
        "y": "1.025 + 0.015*cos(1.1*t)",
        "z": "1.24 + 0.04*sin(t) + 0.01*sin(2.3*t)",
        "alpha": "0.015*sin(0.9*t)",
        "beta": "0.01*cos(1.3*t + 0.5)",
        "gamma": "-0.012*sin(0.6*t + 0.8)",
    },
}
MACHINE_NAMES = ["3ppps", "4ppps", "example-3ppps", "example-4dof", "example-wang2023_layout"]


@dataclass(frozen=True)
class Machine:
    """A machine and its motion as formulas of t (so that it can be sampled anywhere)."""

    mech: Mechanism
    formulas: dict[str, str]

    def trajectory(self, t: Array, mech: Mechanism | None = None) -> Trajectory:
        mech = mech or self.mech
        return trajectory_from_expressions(t, coordinates=mech.coordinates, **self.formulas)


def load(name: str) -> Machine:
    """The machine ``name`` of :data:`MACHINE_NAMES`, with its default friction."""
    if name in PRESET_MOTIONS:
        return Machine(preset(name), PRESET_MOTIONS[name])
    path = EXAMPLES / f"{name.removeprefix('example-')}.toml"
    mech = pa.load_case(path).mechanism
    table = tomllib.loads(path.read_text(encoding="utf-8"))["trajectory"]
    return Machine(mech, {k: table[k] for k in mech.coordinates.names})


def loaded(mech: Mechanism) -> Mechanism:
    """``mech`` with an off-centre centre of mass, a full inertia and drilling loads."""
    inertia = mech.platform.inertia + np.array(
        [[0.0, 6.0, -4.0], [6.0, 0.0, 9.0], [-4.0, 9.0, 0.0]]
    )  # still positive definite and a rigid body's (diagonal ≥ 127 kg m²)
    platform = replace(mech.platform, com=np.array([0.21, -0.13, -0.07]), inertia=inertia)
    return replace(
        mech,
        platform=platform,
        external_force=np.array([150.0, -90.0, -320.0]),
        external_moment=np.array([45.0, 30.0, -12.0]),
    )


# --------------------------------------------------------------------------- the reference


def _rotations(q6: Array) -> tuple[Array, Array, Array]:
    """Rz(γ), Rz(γ) Ry(β) and R = Rz(γ) Ry(β) Rx(α), each (n, 3, 3), from the angles."""
    a, b, g = q6[:, 3], q6[:, 4], q6[:, 5]
    n = q6.shape[0]
    one, zero = np.ones(n), np.zeros(n)

    def mat(rows: list[list[Array]]) -> Array:
        return np.moveaxis(np.array(rows), (0, 1), (1, 2))

    Rx = mat([[one, zero, zero], [zero, np.cos(a), -np.sin(a)], [zero, np.sin(a), np.cos(a)]])
    Ry = mat([[np.cos(b), zero, np.sin(b)], [zero, one, zero], [-np.sin(b), zero, np.cos(b)]])
    Rz = mat([[np.cos(g), -np.sin(g), zero], [np.sin(g), np.cos(g), zero], [zero, zero, one]])
    Rzy = Rz @ Ry
    return Rz, Rzy, Rzy @ Rx


@dataclass(frozen=True)
class Reference:
    """The kinematics of the platform, joints and carriages, computed in this file."""

    R: Array
    P: Array
    v_P: Array
    a_P: Array
    omega: Array
    omega_dot: Array
    zeta: Array
    S: Array
    v_S: Array
    a_S: Array
    d: Array
    v: Array
    a: Array


def reference(mech: Mechanism, q6: Array, qd6: Array, qdd6: Array) -> Reference:
    """The kinematics from the six pose coordinates and their rates (docs/model.md)."""
    Rz, Rzy, R = _rotations(q6)
    ez = np.array([0.0, 0.0, 1.0])
    u = Rz[:, :, 1]  # Rz ŷ
    w = Rzy[:, :, 0]  # Rz Ry x̂
    ad, bd, gd = qd6[:, 3:4], qd6[:, 4:5], qd6[:, 5:6]
    add, bdd, gdd = qdd6[:, 3:4], qdd6[:, 4:5], qdd6[:, 5:6]
    omega = gd * ez + bd * u + ad * w
    u_dot = np.cross(gd * ez, u)  # u turns with Rz
    w_dot = np.cross(gd * ez + bd * u, w)  # w turns with Rz Ry
    omega_dot = gdd * ez + bdd * u + add * w + bd * u_dot + ad * w_dot
    zeta = np.einsum("nij,pj->npi", R, mech.anchors)
    P, v_P, a_P = q6[:, :3], qd6[:, :3], qdd6[:, :3]
    S = P[:, None] + zeta
    v_S = v_P[:, None] + np.cross(omega[:, None], zeta)
    a_S = (
        a_P[:, None]
        + np.cross(omega_dot[:, None], zeta)
        + np.cross(omega[:, None], np.cross(omega[:, None], zeta))
    )
    d, v, a = [], [], []
    for p, pos in enumerate(mech.positioners):
        for axis in pos.axes:
            e = XYZ.index(axis.direction)
            d.append(S[:, p, e] - pos.origin[e])
            v.append(v_S[:, p, e])
            a.append(a_S[:, p, e])
    order = [mech.joint_names.index(n) for n in _joint_names(mech)]
    stack = [np.column_stack(x)[:, np.argsort(order)] for x in (d, v, a)]
    return Reference(R, P, v_P, a_P, omega, omega_dot, zeta, S, v_S, a_S, *stack)


def _joint_names(mech: Mechanism) -> list[str]:
    """Joint names in stack order (positioner by positioner, from the ground up)."""
    return [pos.name + axis.direction for pos in mech.positioners for axis in pos.axes]


def reference_of(mech: Mechanism, traj: Trajectory) -> Reference:
    q6, qd6, qdd6 = mech.coordinates.full_rates(traj.q, traj.qd, traj.qdd, mech.closure)
    return reference(mech, q6, qd6, qdd6)


def carriage_motion(
    mech: Mechanism, ref: Reference, p: int, k: int
) -> tuple[Array, Array, list[int]]:
    """Velocity and acceleration of carriage k of positioner p, and the directions it moves in.

    Carriage k moves with S_p along the directions of the axes at or below it.
    """
    moves = [XYZ.index(a.direction) for a in mech.positioners[p].axes[: k + 1]]
    v, a = np.zeros_like(ref.v_P), np.zeros_like(ref.a_P)
    v[:, moves] = ref.v_S[:, p, moves]
    a[:, moves] = ref.a_S[:, p, moves]
    return v, a, moves


def transmitted(mech: Mechanism, ref: Reference, F: Array) -> dict[str, Array]:
    """T_j = F_p + Σ over the carriages j moves of m_k (a_k − g), by joint name, (n, 3) N."""
    g = np.array([0.0, 0.0, -mech.gravity])
    out = {}
    for p, pos in enumerate(mech.positioners):
        for k, axis in enumerate(pos.axes):
            T = F[:, p].copy()
            for m in range(k, len(pos.axes)):
                _, a_m, _ = carriage_motion(mech, ref, p, m)
                T += pos.axes[m].mass * (a_m - g)
            out[pos.name + axis.direction] = T
    return out


def centre_of_mass(mech: Mechanism, ref: Reference) -> tuple[Array, Array, Array, Array]:
    """ρ = R c, the centre's velocity and acceleration, and I_b = R I Rᵀ."""
    rho = ref.R @ mech.platform.com
    v_C = ref.v_P + np.cross(ref.omega, rho)
    a_C = ref.a_P + np.cross(ref.omega_dot, rho) + np.cross(ref.omega, np.cross(ref.omega, rho))
    I_b = ref.R @ mech.platform.inertia @ np.swapaxes(ref.R, 1, 2)
    return rho, v_C, a_C, I_b


def energy_and_rate(mech: Mechanism, ref: Reference) -> tuple[Array, Array]:
    """Kinetic + potential energy of the platform and every carriage (J) and its exact rate (W).

    d/dt ½ ωᵀ I_b ω = ωᵀ I_b ω̇ (the gyroscopic term does no work).
    """
    m, g = mech.platform.mass, mech.gravity
    rho, v_C, a_C, I_b = centre_of_mass(mech, ref)
    Iw = np.einsum("nij,nj->ni", I_b, ref.omega)
    E = 0.5 * m * np.sum(v_C**2, axis=1) + 0.5 * np.sum(ref.omega * Iw, axis=1)
    E += m * g * (ref.P[:, 2] + rho[:, 2])
    dE = m * np.sum(v_C * a_C, axis=1) + np.einsum("ni,nij,nj->n", ref.omega, I_b, ref.omega_dot)
    dE += m * g * v_C[:, 2]
    for p, pos in enumerate(mech.positioners):
        for k, axis in enumerate(pos.axes):
            v, a, moves = carriage_motion(mech, ref, p, k)
            E += 0.5 * axis.mass * np.sum(v**2, axis=1)
            dE += axis.mass * np.sum(v * a, axis=1)
            if XYZ.index("z") in moves:
                E += axis.mass * g * ref.S[:, p, 2]
                dE += axis.mass * g * v[:, 2]
    return E, dE


def platform_wrench(mech: Mechanism, ref: Reference) -> Array:
    """What the joint forces must supply, about O_t: (Σ F_i, Σ ζ_i × F_i), shape (n, 6).

    From Σ F + m g + F_ext = m a_C and, about the centre of mass,
    Σ (S_i − C) × F_i + M_ext + (P − C) × F_ext = I_b ω̇ + ω × I_b ω,
    moved to O_t: Σ ζ_i × F_i = I_b ω̇ + ω × I_b ω + ρ × (Σ F_i) − M_ext + ρ × F_ext.
    """
    m = mech.platform.mass
    g = np.array([0.0, 0.0, -mech.gravity])
    rho, _, a_C, I_b = centre_of_mass(mech, ref)
    force = m * (a_C - g) - mech.external_force
    Iw = np.einsum("nij,nj->ni", I_b, ref.omega)
    euler = np.einsum("nij,nj->ni", I_b, ref.omega_dot) + np.cross(ref.omega, Iw)
    moment = euler + np.cross(rho, force) - mech.external_moment
    moment += np.cross(rho, mech.external_force)
    return np.concatenate([force, moment], axis=1)


def drives(mech: Mechanism, ref: Reference, F: Array, friction: Array) -> Array:
    """drive_j = T_j·n_j + F_fr,j of every actuator, in actuator order, N."""
    T = transmitted(mech, ref, F)
    cols = []
    for name in mech.actuator_names:
        j = mech.joint_index(name)
        cols.append(T[name][:, XYZ.index(name[-1])] + friction[:, j])
    return np.column_stack(cols)


def second_order(exact: Array, diffs: list[Array], floor: float, what: str) -> None:
    """``diffs``: central differences at h and h/2 of what ``exact`` is the limit of.

    The truncation error is c h² + O(h⁴): it must fall by 4 (within 10 %) and
    the Richardson combination (4 fine − coarse) / 3 must remove at least
    95 % of it. A wrong ``exact`` (off by δ) leaves an error δ that does not
    fall with h, and fails both. Where the truncation is below ``floor`` (the
    differences' cancellation, :func:`cancellation`), as for a quantity whose
    higher derivatives vanish, the differences must instead agree to a few times it.
    """
    coarse, fine = diffs
    e_coarse = np.max(np.abs(coarse - exact))
    e_fine = np.max(np.abs(fine - exact))
    if e_coarse < 16.0 * floor:  # O(h²) from a truncation at round-off
        assert e_fine < 4.0 * floor, what
        return
    richardson = np.max(np.abs((4.0 * fine - coarse) / 3.0 - exact))
    assert e_coarse / e_fine == pytest.approx(4.0, rel=0.1), what
    assert richardson < max(0.05 * e_fine, floor), what


def cancellation(values: Array, h: float, order: int = 1) -> float:
    """Round-off of a central difference of ``values`` at step h: 1e3 ulps of them over hᵒʳᵈᵉʳ."""
    return 1e3 * float(np.finfo(float).eps) * float(np.abs(values).max()) / h**order


# --------------------------------------------------------------------------- kinematics

#: Steps of the central differences, s: at h = 1e-2 s the truncation
#: h²/6 |q'''| ≈ 1e-5 · 0.1 dominates the cancellation (1e-16 / h ≈ 1e-14) by
#: 8 orders, so the O(h²) behaviour is clean; the motions' time scale is ~1 s.
FD_H = (2e-2, 1e-2)
#: Round-off of kinematic quantities of order 1–5 m (per s, per s²) through
#: ~30 operations: 1e-12 is ~1000 ulps of 5 m; a modelling error is ≥ 1e-6.
KIN_ROUND_OFF = 1e-12
T_KIN = np.linspace(0.3, 3.7, 35)


@pytest.mark.parametrize("name", MACHINE_NAMES)
def test_pose_rates_are_the_limits_of_central_differences(name):
    """The six pose coordinates' rates (dependent ones from the closure) vs central differences."""
    machine = load(name)
    mech = machine.mech

    def full(t: Array) -> tuple[Array, Array, Array]:
        tr = machine.trajectory(t)
        return mech.coordinates.full_rates(tr.q, tr.qd, tr.qdd, mech.closure)

    q, qd, qdd = full(T_KIN)
    fd: dict[str, list[Array]] = {"v": [], "a": [], "a2": []}
    for h in FD_H:
        (qm, qdm, _), (qp, qdp, _) = full(T_KIN - h), full(T_KIN + h)
        fd["v"].append((qp - qm) / (2 * h))
        fd["a"].append((qdp - qdm) / (2 * h))
        fd["a2"].append((qp - 2 * q + qm) / h**2)
    h = FD_H[1]
    second_order(qd, fd["v"], cancellation(q, h), f"{name}: q̇")
    second_order(qdd, fd["a"], cancellation(qd, h), f"{name}: q̈ from q̇")
    second_order(qdd, fd["a2"], cancellation(q, h, 2), f"{name}: q̈ from q")


@pytest.mark.parametrize("name", MACHINE_NAMES)
def test_closure_holds_and_the_kinematics_is_the_reference(name):
    """platform_state and joint_state equal the kinematics written here, to round-off.

    The held directions of every S_i read zero (the closure), and d = (S − O)·n.
    """
    machine = load(name)
    mech = machine.mech
    traj = machine.trajectory(T_KIN)
    ref = reference_of(mech, traj)
    ps = platform_state(mech, traj)
    js = joint_state(mech, ps)
    for field in ("R", "P", "v_P", "a_P", "omega", "omega_dot", "zeta", "S", "v_S", "a_S"):
        np.testing.assert_allclose(
            getattr(ps, field), getattr(ref, field), rtol=0, atol=KIN_ROUND_OFF, err_msg=field
        )
    for field in ("d", "v", "a"):
        np.testing.assert_allclose(
            getattr(js, field), getattr(ref, field), rtol=0, atol=KIN_ROUND_OFF, err_msg=field
        )
    held = 0
    for p, pos in enumerate(mech.positioners):
        for e in set(range(3)) - {XYZ.index(a.direction) for a in pos.axes}:
            held += 1
            for x in (ref.S[:, p, e] - pos.origin[e], ref.v_S[:, p, e], ref.a_S[:, p, e]):
                assert np.abs(x).max() < KIN_ROUND_OFF, (pos.name, XYZ[e])
    assert held == mech.n_constraints
    assert np.abs(ref.omega).max() > 1e-3  # the platform does turn


@pytest.mark.parametrize("name", MACHINE_NAMES)
def test_joint_and_platform_rates_are_the_limits_of_central_differences(name):
    """v_P, a_P, ω (from Ṙ Rᵀ), ω̇, v_S, a_S and the joints' v, a against central differences."""
    machine = load(name)
    mech = machine.mech

    def state(t: Array) -> tuple[Any, Any]:
        ps = platform_state(mech, machine.trajectory(t))
        return ps, joint_state(mech, ps)

    mid, jmid = state(T_KIN)
    pairs = {
        "v_P": (mid.v_P, lambda s: s[0].P),
        "a_P": (mid.a_P, lambda s: s[0].v_P),
        "omega_dot": (mid.omega_dot, lambda s: s[0].omega),
        "v_S": (mid.v_S, lambda s: s[0].S),
        "a_S": (mid.a_S, lambda s: s[0].v_S),
        "v": (jmid.v, lambda s: s[1].d),
        "a": (jmid.a, lambda s: s[1].v),
    }
    fd: dict[str, list[Array]] = {k: [] for k in [*pairs, "omega", "a2"]}
    for h in FD_H:
        lo, hi = state(T_KIN - h), state(T_KIN + h)
        for key, (_, of) in pairs.items():
            fd[key].append((of(hi) - of(lo)) / (2 * h))
        skew = np.einsum("nij,nkj->nik", (hi[0].R - lo[0].R) / (2 * h), mid.R)  # Ṙ Rᵀ = [ω]×
        fd["omega"].append(np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1))
        fd["a2"].append((hi[1].d - 2 * jmid.d + lo[1].d) / h**2)
    h = FD_H[1]
    for key, (exact, of) in pairs.items():
        second_order(exact, fd[key], cancellation(of((mid, jmid)), h), f"{name}: {key}")
    second_order(mid.omega, fd["omega"], cancellation(mid.R, h), f"{name}: omega")
    second_order(jmid.a, fd["a2"], cancellation(jmid.d, h, 2), f"{name}: joint a from d")


# --------------------------------------------------------------------------- Newton–Euler

LINEAR = ["dc", "dc-full", "mp", "wpinv"]
#: Equilibrium residuals: forces up to ~6e3 N and levers up to ~2.5 m, a few
#: dozen operations: round-off ~1e-11 N (N·m); 1e-9 as the project's other
#: equilibrium tests. A wrong term (a lever, a gyroscopic or a carriage term)
#: is ≥ 1e-3 N on these motions.
FORCE_ROUND_OFF = 1e-9
T_DYN = np.linspace(0.2, 3.8, 19)


def run(
    name: str,
    method: str,
    *,
    friction: bool = False,
    t: Array = T_DYN,
    options: Any = None,
) -> tuple[Mechanism, InverseDynamicsResult, Reference]:
    machine = load(name)
    mech = loaded(machine.mech if friction else without_friction(machine.mech))
    traj = machine.trajectory(t, mech)
    r = inverse_dynamics(mech, traj, method, options)
    return mech, r, reference_of(mech, traj)


@pytest.mark.parametrize("method", [*LINEAR, "qp", "minmax"])
@pytest.mark.parametrize("name", MACHINE_NAMES)
def test_newton_euler_of_the_platform_about_its_centre_of_mass(name, method):
    """Σ F_i + m g + F_ext = m a_C; Σ (S_i − C)×F_i + M_ext + (P − C)×F_ext = I_b ω̇ + ω×I_b ω.

    Off-centre centre of mass, a full inertia and external loads; friction on,
    so that the passive components carry friction too.
    """
    mech, r, ref = run(name, method, friction=True)
    assert r.converged.all()
    m = mech.platform.mass
    g = np.array([0.0, 0.0, -mech.gravity])
    rho, _, a_C, I_b = centre_of_mass(mech, ref)
    F = r.joint_force
    force = F.sum(axis=1) + m * g + mech.external_force - m * a_C
    C = ref.P + rho
    arm = ref.S - C[:, None]
    Iw = np.einsum("nij,nj->ni", I_b, ref.omega)
    moment = (
        np.cross(arm, F).sum(axis=1)
        + mech.external_moment
        + np.cross(ref.P - C, mech.external_force)
        - np.einsum("nij,nj->ni", I_b, ref.omega_dot)
        - np.cross(ref.omega, Iw)
    )
    assert np.abs(force).max() < FORCE_ROUND_OFF
    assert np.abs(moment).max() < FORCE_ROUND_OFF
    # and the drives are the branches' balances, written out per stack
    np.testing.assert_allclose(
        r.drive, drives(mech, ref, F, r.friction), rtol=0, atol=FORCE_ROUND_OFF
    )
    assert np.abs(F).max() > 100.0  # forces of the weight's size: the bound means something


@pytest.mark.parametrize("name", MACHINE_NAMES)
def test_passive_axes_and_constraints_balance_their_carriages(name):
    """Friction off: a passive axis transmits nothing along itself (T_j·n_j = 0)."""
    mech, r, ref = run(name, "dc")
    T = transmitted(mech, ref, r.joint_force)
    passive = [n for n, act in zip(mech.joint_names, mech.active_mask, strict=True) if not act]
    for joint in passive:
        assert np.abs(T[joint][:, XYZ.index(joint[-1])]).max() < FORCE_ROUND_OFF, joint
    assert bool(passive) == (name == "example-wang2023_layout")


# --------------------------------------------------------------------------- power


#: Pointwise: Σ drive·v + F_ext·v_P + M_ext·ω = dE/dt exactly; powers of
#: ~1e2 W, sums of ~30 products of forces ~5e3 N and speeds ~0.05 m/s:
#: round-off ~30 ε · 5e3 · 0.05 ≈ 1e-12 W (observed ≤ 3e-13 W); 1e-10 W is
#: far below any missing term (one rod's m g v_z alone is ≥ 1e-2 W).
POWER_ROUND_OFF = 1e-10
#: Trapezoidal steps over [0.5, 3.5] s, s: the error is −h²/12 [P'] + O(h⁴).
TRAPEZOID_STEPS = (0.05, 0.025)


def _power(mech: Mechanism, r: InverseDynamicsResult) -> Array:
    act = [mech.joint_index(a) for a in mech.actuator_names]
    return (
        np.sum(r.drive * r.joints.v[:, act], axis=1)
        + r.platform.v_P @ mech.external_force
        + r.platform.omega @ mech.external_moment
    )


@pytest.mark.parametrize("method", LINEAR)
@pytest.mark.parametrize("name", MACHINE_NAMES)
def test_power_of_the_drives_is_the_rate_of_the_energy(name, method):
    """Friction off: the drives' power plus the loads' equals d/dt (T + V) at every sample."""
    mech, r, ref = run(name, method)
    _, dE = energy_and_rate(mech, ref)
    power = _power(mech, r)
    assert np.abs(power).max() > 1.0
    np.testing.assert_allclose(power, dE, rtol=0, atol=POWER_ROUND_OFF)


@pytest.mark.parametrize("name", MACHINE_NAMES)
def test_with_friction_the_drives_power_is_the_energy_rate_plus_the_dissipation(name):
    """Σ drive·v + loads' power − Σ_j F_fr,j v_j (every axis, passive ones too) = dE/dt.

    Active: drive_j = T_j·n_j + F_fr,j; passive: T_j·n_j = −F_fr,j; so the
    friction of every axis, in the direction of motion, is what is dissipated.
    """
    mech, r, ref = run(name, "dc", friction=True)
    assert r.converged.all()
    _, dE = energy_and_rate(mech, ref)
    dissipated = np.sum(r.friction * ref.v, axis=1)
    assert np.abs(dissipated).max() > 1e-2  # W: friction does work
    np.testing.assert_allclose(_power(mech, r) - dissipated, dE, rtol=0, atol=POWER_ROUND_OFF)


@pytest.mark.parametrize("name", MACHINE_NAMES)
def test_work_of_the_drives_over_the_motion_is_the_change_of_energy(name):
    """∫ power dt by the trapezoidal rule → E(t1) − E(t0) as O(h²), Romberg's to O(h⁴)."""
    t0, t1 = 0.5, 3.5
    errors, integrals = [], []
    for h in TRAPEZOID_STEPS:
        t = np.linspace(t0, t1, round((t1 - t0) / h) + 1)
        mech, r, ref = run(name, "dc", t=t)
        E, _ = energy_and_rate(mech, ref)
        P = _power(mech, r)
        work = float(np.sum(0.5 * (P[1:] + P[:-1]) * np.diff(t)))
        integrals.append(work)
        errors.append(work - (E[-1] - E[0]))
    change = E[-1] - E[0]
    assert abs(change) > 1.0  # J: the motion does change the energy
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.1)
    romberg = (4.0 * integrals[1] - integrals[0]) / 3.0
    assert abs(romberg - change) < 0.05 * abs(errors[1])


# --------------------------------------------------------------------------- allocation


def components(mech: Mechanism) -> list[tuple[int, int, bool]]:
    """(positioner, direction, unknown) of every component of every F_i, written out here."""
    out = []
    for p, pos in enumerate(mech.positioners):
        passive = {XYZ.index(a.direction) for a in pos.axes if not a.active}
        out += [(p, e, e not in passive) for e in range(3)]
    return out


def compliance(mech: Mechanism, ref: Reference, p: int, e: int) -> Array:
    """Tip compliance of positioner p's rod along global direction e (m/N), from its data.

    Axial L_a / (E A) along the rod (the top axis), lateral L_f³ / (k E I)
    across it, L_f = free_length + (d_rod − home_height), L_a = L_f + guide_span;
    an active axis along e adds its servo compliance.
    """
    pos = mech.positioners[p]
    rod, top = pos.rod, pos.axes[-1]
    d_rod = ref.S[:, p, XYZ.index(top.direction)] - pos.origin[XYZ.index(top.direction)]
    L_f = rod.free_length + (d_rod - rod.home_height)
    if XYZ.index(top.direction) == e:
        c = (L_f + rod.guide_span) / (rod.E * rod.A)
    else:
        c = L_f**3 / (rod.cantilever_factor * rod.E * rod.I)
    for axis in pos.axes:
        if axis.active and XYZ.index(axis.direction) == e:
            c = c + axis.servo_compliance
    return np.asarray(c)


def wrench_columns(ref: Reference, comps: list[tuple[int, int, bool]]) -> Array:
    """[e; ζ_p × e] of every component, shape (n, 6, len(comps))."""
    cols = []
    for p, e, _ in comps:
        unit = np.zeros(3)
        unit[e] = 1.0
        along = np.broadcast_to(unit, ref.P.shape)
        cols.append(np.concatenate([along, np.cross(ref.zeta[:, p], unit)], axis=1))
    return np.stack(cols, axis=2)


def compatible_forces(mech: Mechanism, ref: Reference) -> Array:
    """The rods' deformation-compatible forces from the assembled system, shape (n, n_pos, 3).

    Unknowns: the force components f, the platform's small displacement
    δ = (translation, rotation) and the known (passive) components. Rows:
    compatibility C f − Gᵀ δ = 0 (each rod's tip moves with the rigid
    platform; a passive slide takes up its own direction, so it has no row),
    the passive balances f_k = −Σ m (a − g)·n_k (friction off), and the
    platform's six equations G f = w. Solved per sample with numpy, scaled
    so that every block is of order 1.
    """
    comps = components(mech)
    G = wrench_columns(ref, comps)
    w = platform_wrench(mech, ref)
    n, m = ref.P.shape[0], len(comps)
    T0 = transmitted(mech, ref, np.zeros_like(ref.S))  # carriages' share, F = 0
    out = np.empty((n, m))
    c_unit = 1e-9  # m/N: compliances are 1e-10 ... 1e-7
    for s in range(n):
        A = np.zeros((m + 6, m + 6))
        b = np.zeros(m + 6)
        for k, (p, e, unknown) in enumerate(comps):
            if unknown:
                A[k, k] = compliance(mech, ref, p, e)[s] / c_unit
                A[k, m:] = -G[s, :, k]
            else:
                pos = mech.positioners[p]
                joint = pos.name + XYZ[e]
                A[k, k] = 1.0
                b[k] = -T0[joint][s, e]
        A[m:, :m] = G[s]
        b[m:] = w[s]
        out[s] = np.linalg.solve(A, b)[:m]
    return out.reshape(n, len(mech.positioners), 3)


#: dc against the assembled system: two solves of one linear problem whose
#: stiffness ratio across/along a rod is ~50 and levers ~2 m, forces ~5e3 N:
#: forward errors ~κ ε |f| with κ ≲ 1e3, about 1e-9 N (observed ≤ 2e-12 N);
#: dc − mp is ≥ 6 N on every machine here.
DC_TOL = 1e-9


@pytest.mark.parametrize("name", MACHINE_NAMES)
def test_dc_is_the_assembled_compatibility_solution(name):
    """dc (closed form) = the rods' compatibility system assembled and solved here."""
    mech, r, ref = run(name, "dc")
    F = compatible_forces(mech, ref)
    np.testing.assert_allclose(r.joint_force, F, rtol=0, atol=DC_TOL)
    mp = run(name, "mp")[1]
    assert np.abs(mp.joint_force - F).max() > 1e3 * DC_TOL  # the check tells dc from mp


@pytest.mark.parametrize("name", MACHINE_NAMES)
def test_mp_and_wpinv_are_the_least_norm_solutions(name):
    """mp = G_u⁺ w' with numpy's pinv; wpinv = argmin fᵀ W f, from its KKT system."""
    mech, mp, ref = run(name, "mp")
    comps = components(mech)
    unknown = [k for k, c in enumerate(comps) if c[2]]
    known = [k for k, c in enumerate(comps) if not c[2]]
    G = wrench_columns(ref, comps)
    f_all = mp.joint_force.reshape(mp.t.size, -1)
    rhs = platform_wrench(mech, ref) - np.einsum("nik,nk->ni", G[:, :, known], f_all[:, known])
    Gu = G[:, :, unknown]
    f_mp = np.einsum("nki,ni->nk", np.linalg.pinv(Gu), rhs)
    np.testing.assert_allclose(f_all[:, unknown], f_mp, rtol=0, atol=DC_TOL)
    weights = np.random.default_rng(1).uniform(0.2, 5.0, len(unknown))
    names = [mech.positioners[p].name + XYZ[e] for p, e, u in comps if u]
    assert mech.component_names == tuple("F" + n for n in names)  # the same unknowns
    by_name = dict(zip(mech.component_names, weights.tolist(), strict=True))
    wp = run(name, "wpinv", options={"weights": by_name})[1]
    Winv = np.diag(1.0 / weights)
    gram = Gu @ Winv @ np.swapaxes(Gu, 1, 2)
    f_wp = np.einsum("ij,nkj,nk->ni", Winv, Gu, np.linalg.solve(gram, rhs[..., None])[..., 0])
    f_got = wp.joint_force.reshape(wp.t.size, -1)[:, unknown]
    np.testing.assert_allclose(f_got, f_wp, rtol=0, atol=DC_TOL)
    assert np.abs(f_wp - f_mp).max() > 1e3 * DC_TOL


#: Bounds on the result: the solvers' tolerance, as tests/_helpers.py TOL_BOUND.
BOUND_TOL = 1e-6


#: minmax keeps its largest scaled drive within optimum_rtol = 1e-3 of the
#: minimum (plus 1e-9 for an optimum near 0, docs/model.md "minmax: the tie-break").
MINMAX_RTOL = 1e-3
BOUNDED = [("3ppps", "Ax"), ("4ppps", "1x"), ("example-4dof", "Bx")]


def _bounded(
    name: str, actuator: str, method: str
) -> tuple[Mechanism, InverseDynamicsResult, Reference, float, Array]:
    """``method`` with ``actuator``'s drive bounded by half of dc's peak and ‖f_int‖ ≤ 400 N.

    Returns the machine, the result, the reference kinematics, the bound and
    the drives recomputed here from the joint forces.
    """
    mech, dc, ref = run(name, "dc")
    k = mech.actuator_names.index(actuator)
    bound = 0.5 * float(np.abs(dc.drive[:, k]).max())
    options = {"drive_bounds": {actuator: [-bound, bound]}, "internal_force": F_INT_MAX}
    _, r, _ = run(name, method, options=options)
    assert (r.status == pa.SampleStatus.OK).all(), r.message
    drive = drives(mech, ref, r.joint_force, np.zeros_like(r.friction))
    np.testing.assert_allclose(drive, r.drive, rtol=0, atol=FORCE_ROUND_OFF)
    # every bound kept: the given one, the machine's default for the others
    lower, upper = Limits.defaults(mech).drive.T.copy()
    lower[k], upper[k] = -bound, bound
    assert np.all(drive <= upper + BOUND_TOL) and np.all(drive >= lower - BOUND_TOL)
    # the internal force, recomputed with numpy's pinv of G over the unknowns
    comps = components(mech)
    unknown = [i for i, c in enumerate(comps) if c[2]]
    Gu = wrench_columns(ref, comps)[:, :, unknown]
    f = r.joint_force.reshape(r.t.size, -1)[:, unknown]
    f_int = f - np.einsum("nij,njk,nk->ni", np.linalg.pinv(Gu), Gu, f)
    assert np.linalg.norm(f_int, axis=1).max() <= F_INT_MAX + BOUND_TOL
    np.testing.assert_allclose(np.linalg.norm(f_int, axis=1), r.internal_force, rtol=0, atol=1e-6)
    # and the platform is held
    w = platform_wrench(mech, ref)
    G = wrench_columns(ref, comps)
    held = np.einsum("nik,nk->ni", G, r.joint_force.reshape(r.t.size, -1)) - w
    assert np.abs(held).max() < FORCE_ROUND_OFF
    return mech, r, ref, bound, drive


#: ‖f_int‖₂ bound of the limit-aware runs, N (the default 500 N, tightened).
F_INT_MAX = 400.0


@pytest.mark.parametrize(("name", "actuator"), BOUNDED)
def test_qp_keeps_a_bound_dc_breaks_and_sits_on_it(name, actuator):
    """qp (nearest dc) with a drive bound at half of dc's peak: kept, and active at the peak."""
    mech, _, _, bound, drive = _bounded(name, actuator, "qp")
    k = mech.actuator_names.index(actuator)
    assert np.abs(drive[:, k]).max() == pytest.approx(bound, abs=1e-3 * bound)


@pytest.mark.parametrize(("name", "actuator"), BOUNDED)
def test_minmax_keeps_the_bounds_and_is_no_worse_than_qp(name, actuator):
    """minmax's largest scaled drive max_k |drive_k| / s_k is at most qp's (a feasible point).

    s_k = max(|lower_k|, |upper_k|); the bounded actuator's scale is the bound.
    """
    mech, _, _, bound, drive = _bounded(name, actuator, "minmax")
    _, _, _, _, qp = _bounded(name, actuator, "qp")
    k = mech.actuator_names.index(actuator)
    scale = np.abs(Limits.defaults(mech).drive).max(axis=1)
    scale[k] = bound
    tau, tau_qp = (np.max(np.abs(x) / scale, axis=1) for x in (drive, qp))
    assert np.all(tau <= tau_qp * (1 + MINMAX_RTOL) + 1e-9)
    assert np.mean(tau < tau_qp) > 0.5  # it does improve on qp's point


# --------------------------------------------------------------------------- refinement

#: Backward Euler of the bristle state is first order: successive differences
#: of a step-halving sequence shrink by 2 (1.8 ... 2.2, as tests/dynamics/test_friction.py).
RATIO_FIRST_ORDER = (1.8, 2.2)
FRICTION_STEPS = (0.02, 0.01, 0.005)


def test_stateful_friction_drives_converge_at_first_order_as_the_step_halves():
    """wang2023_layout (elastoplastic passive carriages): drives at common times, steps halving."""
    machine = load("example-wang2023_layout")
    coarse = FRICTION_STEPS[0]
    drive = []
    for h in FRICTION_STEPS:
        t = np.linspace(0.0, 8.0, round(8.0 / h) + 1)
        r = inverse_dynamics(machine.mech, machine.trajectory(t), "dc")
        assert r.converged.all()
        drive.append(r.drive[:: round(coarse / h)])
    d1, d2 = (np.abs(b - a).max() for a, b in zip(drive, drive[1:], strict=False))
    assert d2 > 1e-3  # N: the passive axes' friction does depend on the step
    assert RATIO_FIRST_ORDER[0] < d1 / d2 < RATIO_FIRST_ORDER[1]
