"""A machine built in Python is checked as a case file's is: no NaN, no negative mass."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import posture_align as pa
from dynamics.presets import ppps3
from posture_align.errors import ConfigError

INERTIA = np.diag([100.0, 300.0, 380.0])


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: pa.Platform(float("nan"), np.zeros(3), INERTIA),
         "mechanism.platform.mass: expected a finite number > 0 kg, got nan"),
        (lambda: pa.Platform(-400.0, np.zeros(3), INERTIA),
         "mechanism.platform.mass: expected a finite number > 0 kg, got -400.0"),
        (lambda: pa.Platform(400.0, np.array([0.0, np.inf, 0.0]), INERTIA),
         "mechanism.platform.com: expected finite numbers"),
        (lambda: pa.Platform(400.0, np.zeros(3), np.diag([-100.0, 300.0, 380.0])),
         "mechanism.platform.inertia: expected a positive definite matrix"),
        (lambda: pa.Platform(400.0, np.zeros(3), np.diag([1.0, 1.0, 380.0])),
         "break the triangle inequality"),
    ],
)  # fmt: skip
def test_a_platform_no_rigid_body_has_is_refused(build, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("[", r"\[")):
        build()


def test_a_positioners_axes_rod_and_arrays_are_checked_naming_the_field():
    a = ppps3().positioners[0]
    cases = [
        (lambda: replace(a, rod=replace(a.rod, E=-1.0)),
         "mechanism.positioners.A.rod.E: expected a finite number > 0 Pa, got -1.0"),
        (lambda: replace(a, rod=replace(a.rod, guide_span=float("nan"))),
         "mechanism.positioners.A.rod.guide_span: expected a finite number >= 0 m, got nan"),
        (lambda: replace(a, axes=(replace(a.axes[0], mass=-1.0), *a.axes[1:])),
         "mechanism.positioners.A.axes[0].mass: expected a finite number >= 0 kg, got -1.0"),
        (lambda: replace(a, anchor=np.array([0.0, np.nan, 0.0])),
         "mechanism.positioners.A.anchor: expected finite numbers"),
    ]  # fmt: skip
    for build, message in cases:
        with pytest.raises(ConfigError) as err:
            build()
        assert str(err.value).startswith(message), err.value
    # a horizontal rod's home height may be 0 or below: a joint displacement
    assert replace(a, rod=replace(a.rod, home_height=-0.2)).rod.home_height == -0.2


def test_names_that_differ_in_letter_case_only_are_refused():
    """They name the columns of a measured log, which is read regardless of letter case."""
    m = ppps3()
    renamed = (m.positioners[0], m.positioners[1], replace(m.positioners[2], name="a"))
    with pytest.raises(ConfigError, match=r"name 'a' occurs twice \(as 'A': letter case aside\)"):
        replace(m, positioners=renamed)


def test_the_inverse_dynamics_of_a_platform_nothing_holds_is_refused():
    """Three collinear anchors: no rotation about their line is held; the API refuses it as the
    command line does, rather than allocating on a singular platform matrix."""
    m = ppps3()
    anchors = ([-1.5, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, 0.0, 0.0])
    col = replace(
        m,
        positioners=tuple(
            replace(p, anchor=np.array(a)) for p, a in zip(m.positioners, anchors, strict=True)
        ),
    )
    t = np.linspace(0.0, 1.0, 11)
    motion = {c: "0" for c in ("x", "y", "alpha", "beta", "gamma")}
    traj = pa.trajectory_from_expressions(t, coordinates=col.coordinates, z="1.0", **motion)
    with pytest.raises(ConfigError, match="the platform is not held"):
        pa.inverse_dynamics(col, traj, method="dc")
