"""Built-in machines. ``wang2023`` is the PS-PPS-2PPPS machine of MODEL.md §1–§3."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dynamics.friction import FrictionModel, FrictionParams, NormalLoad
from dynamics.mechanism import Axis, Mechanism, Platform, Positioner, Rod
from dynamics.pose import Z_ALPHA_BETA
from posture_align.errors import ConfigError

#: Geometry of the paper's machine, m (MODEL.md §1).
L_SPACING, W_SPACING, H_DEPTH = 4.410, 2.050, 0.240
#: Masses, kg (MODEL.md §2, paper Table I).
PLATFORM_MASS, ROD_MASS, X_CARRIAGE_MASS, Y_CARRIAGE_MASS = 561.0, 33.3, 75.9, 35.2
#: Assumed inertia of the platform about its CoM, frame t, kg·m² (uniform box l × w × h).
PLATFORM_INERTIA = (199.2, 911.9, 1105.6)
#: Home pose in the preset's coordinates (z, α, β), ``Z_ALPHA_BETA``.
HOME_POSE = (1.240, 0.0, 0.0)


def default_friction(direction: str, active: bool) -> FrictionParams:
    """Assumed friction of an axis (MODEL.md §3 defaults).

    Rods (z) and the active x axis: Coulomb with μ_c = 0.005, normal load the
    Euclidean norm across the axis for rods and the sum of absolute values for
    carriages; passive carriages: elastoplastic.
    """
    normal = NormalLoad.EUCLIDEAN if direction == "z" else NormalLoad.SUM_ABS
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
            index=i,
            axes=tuple(Axis(d, act, m, default_friction(d, act)) for d, act, m in stacks[i]),
            origin=np.array(origins[i]),
            anchor=np.array(anchors[i]),
            rod=Rod(),
        )
        for i in (1, 2, 3, 4)
    )
    platform = Platform(mass=PLATFORM_MASS, com=np.zeros(3), inertia=np.diag(PLATFORM_INERTIA))
    return Mechanism(
        positioners=positioners, platform=platform, gravity=9.8, coordinates=Z_ALPHA_BETA
    )


PRESETS: dict[str, Callable[[], Mechanism]] = {"wang2023": wang2023}


def preset(name: str) -> Mechanism:
    """Build a preset mechanism by name; an unknown name lists the known ones."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ConfigError(
            f"mechanism.preset: unknown preset {name!r}; known: {', '.join(sorted(PRESETS))}"
        ) from None
