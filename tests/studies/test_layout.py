"""Layouts written out in the case file ([[mechanism.positioners]], MODEL.md §8)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

import posture_align as pa
from dynamics.presets import ppps3, wang2023
from studies.case import build_mechanism
from studies.config import load_case
from tests._helpers import run, write

EXAMPLES = Path(__file__).resolve().parents[2] / "studies" / "examples"
#: The issue's bound: the written-out machine gives the preset's numbers to 1e-9
#: (N, and m for the kinematics); the parts are built from the same floats.
TOL = 1e-9

PAPER_TRAJECTORY = """
[trajectory]
kind = "expression"
time = { start = 0.0, stop = 2.0, step = 0.1 }
z = "1.240 + 0.060*sin(t)"
alpha = "t/300"
beta = "t/600"
"""

# The issue's positioner A, a YZ positioner held along x and a full active C.
LAYOUT = """
[mechanism.platform]
mass = 420.0
com = [0.1, -0.05, -0.08]
inertia = [[90.0, 2.0, -1.0], [2.0, 300.0, 3.0], [-1.0, 3.0, 370.0]]

[[mechanism.positioners]]
name = "A"
origin = [0.0, 0.0, 0.0]
anchor = [-1.4, -0.7, -0.2]
axes = [
  { direction = "x", active = true,  mass = 90.0 },
  { direction = "y", active = false, mass = 60.0 },
  { direction = "z", active = true,  mass = 35.0 },
]
[mechanism.positioners.rod]
E = 2.05e11
A = 5.5e-3
I = 4.0e-6
free_length = 0.3825
guide_span = 0.308
home_height = 1.0

[[mechanism.positioners]]
name = "B_2"
origin = [2.8, 0.0, 0.0]
anchor = [1.4, -0.7, -0.2]
axes = [
  { direction = "y", active = true, mass = 60.0 },
  { direction = "z", active = true, mass = 35.0 },
]

[[mechanism.positioners]]
name = "C-3"
origin = [1.4, 1.5, 0.0]
anchor = [0.0, 0.8, -0.2]
axes = [
  { direction = "y", active = true, mass = 60.0 },
  { direction = "x", active = true, mass = 90.0 },
  { direction = "z", active = true, mass = 35.0 },
]
"""


def test_the_issue_layout_round_trips_into_the_machine(tmp_path):
    mech = build_mechanism(load_case(write(tmp_path, "[mechanism]\n" + LAYOUT)).mechanism)
    assert mech.positioner_names == ("A", "B_2", "C-3")
    assert mech.joint_names == ("Ax", "Ay", "Az", "B_2y", "B_2z", "C-3x", "C-3y", "C-3z")
    assert mech.actuator_names == ("Ax", "Az", "B_2y", "B_2z", "C-3x", "C-3y", "C-3z")
    assert mech.component_names[:5] == ("FAx", "FAz", "FB_2x", "FB_2y", "FB_2z")
    a, b, _ = mech.positioners
    assert [(x.direction, x.active, x.mass) for x in a.axes] == [
        ("x", True, 90.0),
        ("y", False, 60.0),
        ("z", True, 35.0),
    ]
    np.testing.assert_array_equal(a.anchor, [-1.4, -0.7, -0.2])
    np.testing.assert_array_equal(b.origin, [2.8, 0.0, 0.0])
    assert a.rod == b.rod == wang2023().positioners[0].rod
    assert mech.platform.mass == 420.0
    np.testing.assert_array_equal(mech.platform.inertia[0], [90.0, 2.0, -1.0])
    assert (mech.n_constraints, mech.dof, mech.n_unknowns, mech.redundancy) == (1, 5, 8, 2)


def test_per_joint_tables_work_by_the_new_names(tmp_path):
    text = f"""
        [mechanism]
        {LAYOUT}
        [mechanism.masses]
        Ay = 61.0
        [mechanism.friction.axes.B_2y]
        model = "none"
        [mechanism.servo_compliance]
        Az = 1e-9
        [mechanism.rods.B_2]
        A = 2.75e-3
    """
    mech = build_mechanism(load_case(write(tmp_path, text)).mechanism)
    a, b, _ = mech.positioners
    assert a.axes[1].mass == 61.0
    assert b.axes[0].friction.model.value == "none"
    assert a.axes[2].servo_compliance == 1e-9
    assert b.rod.A == 2.75e-3 and a.rod.A == 5.5e-3


def test_rods_by_positioner_name_of_the_paper_machine(tmp_path):
    mech = build_mechanism(load_case(write(tmp_path, "[mechanism.rods.3]\nA = 1e-3\n")).mechanism)
    assert [p.rod.A for p in mech.positioners] == [5.5e-3, 5.5e-3, 1e-3, 5.5e-3]


def test_the_wang2023_layout_builds_the_preset():
    mech = build_mechanism(load_case(EXAMPLES / "wang2023_layout.toml").mechanism)
    assert mech == wang2023()


def test_the_wang2023_layout_gives_the_presets_inverse_dynamics():
    """The written-out machine along the paper trajectory: drives and joint forces to 1e-9."""
    layout = pa.inverse_dynamics(pa.load_case(EXAMPLES / "wang2023_layout.toml"))
    paper = pa.inverse_dynamics(pa.load_case(EXAMPLES / "paper.toml"))
    assert layout.joint_names == paper.joint_names
    np.testing.assert_allclose(layout.drive, paper.drive, rtol=0, atol=TOL)
    np.testing.assert_allclose(layout.joint_force, paper.joint_force, rtol=0, atol=TOL)
    np.testing.assert_allclose(layout.f, paper.f, rtol=0, atol=TOL)
    np.testing.assert_allclose(layout.joints.d, paper.joints.d, rtol=0, atol=TOL)


def test_the_3ppps_layout_builds_the_preset():
    mech = build_mechanism(load_case(EXAMPLES / "3ppps.toml").mechanism)
    preset = ppps3()
    assert mech.positioners == preset.positioners
    assert mech.platform.mass == preset.platform.mass
    # the file gives the box inertia to 2 decimals, as computed exactly
    np.testing.assert_allclose(mech.platform.inertia, preset.platform.inertia, rtol=1e-15)
    assert (mech.dof, mech.n_unknowns, mech.redundancy) == (6, 9, 3)


# ---------------------------------------------------------------- bad layouts


def positioner(name="A", axes='{ direction = "z", active = true, mass = 1.0 }', extra=""):
    return f"""
        [[mechanism.positioners]]
        name = "{name}"
        origin = [0.0, 0.0, 0.0]
        anchor = [0.0, 0.0, 0.0]
        axes = [{axes}]
        {extra}
    """


def xyz(x_active: str) -> str:
    """The axes of a full x, y, z stack, ``x_active`` "true" or "false"."""
    return ", ".join(
        f'{{ direction = "{d}", active = {a}, mass = 1.0 }}'
        for d, a in (("x", x_active), ("y", "true"), ("z", "true"))
    )


def three(ax: str = "true") -> str:
    """Three full stacks at the corners of a triangle; x axes active or not."""
    return "".join(
        positioner(n, xyz(ax)).replace("anchor = [0.0, 0.0, 0.0]", f"anchor = [{x}, {y}, -0.2]")
        for n, x, y in (("A", -1.5, -0.8), ("B", 1.5, -0.8), ("C", 0.0, 0.8))
    )


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        (
            three("false"),
            "every x axis is passive (Ax Bx Cx): nothing holds the platform along x",
        ),
        (
            positioner(
                axes='{ direction = "z", active = true, mass = 1.0 }, '
                '{ direction = "z", active = true, mass = 1.0 }'
            ),
            "mechanism.positioners.A.axes: direction 'z' twice in one stack",
        ),
        (positioner(axes=""), "mechanism.positioners.0.axes: list should have at least 1 item"),
        (positioner(name="a/b"), "mechanism.positioners.0.name: expected 1 to 32 letters"),
        (positioner(name=".."), "mechanism.positioners.0.name: expected 1 to 32 letters"),
        (three() + positioner("B"), "mechanism.positioners: name 'B' occurs twice"),
        (
            positioner(axes='{ direction = "w", active = true, mass = 1.0 }'),
            "mechanism.positioners.0.axes.0.direction",
        ),
        (
            positioner(axes='{ direction = "z", active = true, mas = 1.0 }'),
            "mechanism.positioners.0.axes.0.mas: unknown key; did you mean "
            "'mechanism.positioners.0.axes.0.mass'?",
        ),
        (
            positioner(extra="ancor = [0.0, 0.0, 0.0]"),
            "did you mean 'mechanism.positioners.0.anchor'",
        ),
        (
            positioner(axes='{ direction = "z", active = true, mass = -1.0 }'),
            "mechanism.positioners.0.axes.0.mass",
        ),
        (three() + "[mechanism.masses]\n1z = 3.0\n", "mechanism.masses.1z: unknown joint"),
        (
            three() + "[mechanism.rods.D]\nA = 1e-3\n",
            "mechanism.rods.D: unknown positioner; known: A B C",
        ),
        (three() + "[limits.stroke]\n3z = [0.7, 1.3]\n", "limits.stroke.3z: unknown joint"),
        (three() + "[mechanism.friction.axes.Dz]\nmu_c = 0.1\n", "mechanism.friction.axes.Dz"),
    ],
)
def test_bad_layouts_exit_2_naming_the_field(tmp_path, capsys, text, expect):
    case = write(tmp_path, "[mechanism]\n" + text + PAPER_TRAJECTORY)
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 2, err
    assert expect in err
    assert "Traceback" not in err


def test_the_machine_states_its_mobility_when_a_case_builds_it(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="studies.case")
    build_mechanism(load_case(write(tmp_path, "[mechanism]\n" + LAYOUT)).mechanism)
    assert (
        "5 DOF (6 - 1 constraints); 5 independent coordinates to choose; 7 actuators "
        "Ax Az B_2y B_2z C-3x C-3y C-3z; 8 unknown force components; redundancy r = 2"
    ) in caplog.text
