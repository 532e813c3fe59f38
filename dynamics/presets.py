"""Built-in machines (MODEL.md §1–§3, §8).

``wang2023`` is the paper's PS-PPS-2PPPS machine; ``3ppps`` (a wing-panel
3-PPPS, 6 DOF, r = 3) and ``4ppps`` (a fuselage-section cradle: the paper's
geometry with four full PPPS stacks, 6 DOF, r = 6) are assumed machines of
MODEL.md §8: their values are not from the paper.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from dynamics.friction import FrictionModel, FrictionParams, default_normal_load
from dynamics.mechanism import Axis, Mechanism, Platform, Positioner, Rod
from posture_align.errors import ConfigError

#: Geometry of the paper's machine, m (MODEL.md §1).
L_SPACING, W_SPACING, H_DEPTH = 4.410, 2.050, 0.240
#: Masses, kg (MODEL.md §2, paper Table I).
PLATFORM_MASS, ROD_MASS, X_CARRIAGE_MASS, Y_CARRIAGE_MASS = 561.0, 33.3, 75.9, 35.2
#: Assumed inertia of the platform about its CoM, frame t, kg·m² (uniform box l × w × h).
PLATFORM_INERTIA = (199.2, 911.9, 1105.6)
#: Home pose in the preset's coordinates (z, α, β), ``Z_ALPHA_BETA``.
HOME_POSE = (1.240, 0.0, 0.0)


def default_friction(active: bool, rod: bool) -> FrictionParams:
    """Assumed friction of an axis (MODEL.md §3 defaults), by its role in the stack.

    Active axes: Coulomb with μ_c = 0.005; passive axes: elastoplastic. The
    normal load is the Euclidean norm across the axis for a rod (the top axis
    of a stack, whatever its direction; paper Eq. 57) and the sum of absolute
    values for a carriage below it (Eqs. 24, 68): see
    :func:`dynamics.friction.default_normal_load`.

    Parameters
    ----------
    active : bool
        Whether the axis is driven.
    rod : bool
        Whether it is the top axis of its stack.
    """
    normal = default_normal_load(rod)
    if active:
        return FrictionParams(model=FrictionModel.COULOMB, mu_c=0.005, sigma2=0.0, normal=normal)
    return FrictionParams(
        model=FrictionModel.ELASTOPLASTIC,
        mu_c=0.005,
        F_s=20.0,
        sigma0=1e6,
        sigma1=1e3,
        sigma2=50.0,
        v_s=1e-3,
        j_s=2.0,
        k_ba=0.7,
        normal=normal,
    )


def wang2023() -> Mechanism:
    """The paper's PS-PPS-2PPPS posture alignment mechanism, every value of MODEL.md §2–§3."""
    l, w, h = L_SPACING, W_SPACING, H_DEPTH
    stacks = {  # from the ground up: (direction, active, carriage mass)
        1: (("z", True, ROD_MASS),),
        2: (("x", True, X_CARRIAGE_MASS), ("z", True, ROD_MASS)),
        3: (("y", False, Y_CARRIAGE_MASS), ("x", False, X_CARRIAGE_MASS), ("z", True, ROD_MASS)),
        4: (("y", False, Y_CARRIAGE_MASS), ("x", False, X_CARRIAGE_MASS), ("z", True, ROD_MASS)),
    }
    origins = {1: (0.0, 0.0, 0.0), 2: (-l, 0.0, 0.0), 3: (-l, w, 0.0), 4: (0.0, w, 0.0)}
    anchors = {
        1: (l / 2, -w / 2, -h),
        2: (-l / 2, -w / 2, -h),
        3: (-l / 2, w / 2, -h),
        4: (l / 2, w / 2, -h),
    }
    positioners = tuple(
        Positioner(
            name=str(i),
            axes=_stack(stacks[i]),
            origin=np.array(origins[i]),
            anchor=np.array(anchors[i]),
            rod=Rod(),
        )
        for i in (1, 2, 3, 4)
    )
    platform = Platform(mass=PLATFORM_MASS, com=np.zeros(3), inertia=np.diag(PLATFORM_INERTIA))
    # The coordinates: the closure's default choice, z alpha beta (Z_ALPHA_BETA).
    return Mechanism(positioners=positioners, platform=platform, gravity=9.8)


#: 3-PPPS (assumed, MODEL.md §8): spherical-joint centres λ_A, λ_B, λ_C in frame t, m.
PPPS3_ANCHORS = {"A": (-1.5, -0.8, -0.2), "B": (1.5, -0.8, -0.2), "C": (0.0, 0.8, -0.2)}
#: 3-PPPS platform: mass, kg, and the uniform box it is taken as, m (inertia about O_t).
PPPS3_PLATFORM_MASS, PPPS3_BOX = 420.0, (3.4, 1.9, 0.2)
#: 3-PPPS carriage masses by direction, kg: x and y carriages, and the z rod.
PPPS3_MASSES = {"x": 90.0, "y": 60.0, "z": 35.0}
#: Home pose of the 3-PPPS: P = (0, 0, 1.2) m, R = I (every d_z = 1.000, d_x = d_y = 0).
PPPS3_HOME = (0.0, 0.0, 1.2, 0.0, 0.0, 0.0)


def box_inertia(mass: float, sides: tuple[float, float, float]) -> NDArray[np.float64]:
    """Inertia of a uniform box about its centre, shape (3, 3), kg·m².

    Parameters
    ----------
    mass : float
        kg.
    sides : tuple of 3 float
        Edge lengths along x, y, z, m.
    """
    a, b, c = sides
    return np.diag([mass * (b * b + c * c), mass * (a * a + c * c), mass * (a * a + b * b)]) / 12


def _stack(axes: tuple[tuple[str, bool, float], ...]) -> tuple[Axis, ...]:
    """Axes (direction, active, mass) from the ground up, with the friction defaults by role."""
    top = len(axes) - 1
    return tuple(
        Axis(d, act, m, default_friction(act, rod=k == top)) for k, (d, act, m) in enumerate(axes)
    )


def _active_stack(directions: str, masses: dict[str, float]) -> tuple[Axis, ...]:
    """Axes of a stack, all active, with the preset's friction defaults."""
    return _stack(tuple((d, True, masses[d]) for d in directions))


def ppps3() -> Mechanism:
    """An assumed wing-panel 3-PPPS machine (MODEL.md §8, preset ``3ppps``).

    Three positioners A, B, C, each the stack x, y, z (from the ground up), all
    9 axes active; O_i = λ_i with z = 0, so the home pose :data:`PPPS3_HOME`
    gives d_z = 1.000 and d_x = d_y = 0. Platform 420 kg, CoM at O_t, inertia
    of a uniform 3.4 × 1.9 × 0.2 m box; carriages x 90 kg, y 60 kg, rod 35 kg;
    rods as the paper's (MODEL.md §2). Every value is assumed.
    """
    positioners = tuple(
        Positioner(
            name=name,
            axes=_active_stack("xyz", PPPS3_MASSES),
            origin=np.array([lam[0], lam[1], 0.0]),
            anchor=np.array(lam),
            rod=Rod(),
        )
        for name, lam in PPPS3_ANCHORS.items()
    )
    platform = Platform(
        mass=PPPS3_PLATFORM_MASS,
        com=np.zeros(3),
        inertia=box_inertia(PPPS3_PLATFORM_MASS, PPPS3_BOX),
    )
    # 6 DOF: the coordinates are all six, x y z alpha beta gamma (the default choice).
    return Mechanism(positioners=positioners, platform=platform, gravity=9.8)


def ppps4() -> Mechanism:
    """An assumed fuselage-section cradle (MODEL.md §8, preset ``4ppps``).

    The paper's geometry, platform and masses (MODEL.md §1–§2) with every
    positioner a full y, x, z stack and all 12 axes active. The stacks and
    their actuation are assumed.
    """
    paper = wang2023()
    masses = {"y": Y_CARRIAGE_MASS, "x": X_CARRIAGE_MASS, "z": ROD_MASS}
    positioners = tuple(
        replace(pos, axes=_active_stack("yxz", masses)) for pos in paper.positioners
    )
    # The paper's coordinates were its default choice: the cradle chooses anew, all six.
    return replace(paper, positioners=positioners)


PRESETS: dict[str, Callable[[], Mechanism]] = {
    "wang2023": wang2023,
    "3ppps": ppps3,
    "4ppps": ppps4,
}


#: The presets built so far, by name and builder: a :class:`Mechanism` is immutable, so
#: every case of a process starts from the one object (built, decomposed, once).
_BUILT: dict[tuple[str, Callable[[], Mechanism]], Mechanism] = {}


def preset(name: str) -> Mechanism:
    """A preset mechanism by name, built once then shared; an unknown name lists the known ones."""
    try:
        build = PRESETS[name]
    except KeyError:
        raise ConfigError(
            f"mechanism.preset: unknown preset {name!r}; known: {', '.join(sorted(PRESETS))}"
        ) from None
    key = (name, build)
    if key not in _BUILT:
        _BUILT[key] = build()
    return _BUILT[key]
