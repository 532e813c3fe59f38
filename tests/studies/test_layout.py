"""Layouts written out in the case file ([[mechanism.positioners]], MODEL.md §8)."""

from __future__ import annotations

import json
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
        (positioner(axes=""), "mechanism.positioners[0].axes: list should have at least 1 item"),
        (positioner(name="a/b"), "mechanism.positioners[0].name: expected 1 to 32 letters"),
        (positioner(name=".."), "mechanism.positioners[0].name: expected 1 to 32 letters"),
        (three() + positioner("B"), "mechanism.positioners: name 'B' occurs twice"),
        (
            positioner(axes='{ direction = "w", active = true, mass = 1.0 }'),
            "mechanism.positioners[0].axes[0].direction",
        ),
        (
            positioner(axes='{ direction = "z", active = true, mas = 1.0 }'),
            "mechanism.positioners[0].axes[0].mas: unknown key; did you mean "
            "'mechanism.positioners[0].axes[0].mass'?",
        ),
        (
            positioner(extra="ancor = [0.0, 0.0, 0.0]"),
            "did you mean 'mechanism.positioners[0].anchor'",
        ),
        (
            positioner(axes='{ direction = "z", active = true, mass = -1.0 }'),
            "mechanism.positioners[0].axes[0].mass",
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
    from studies.case import MACHINES
    from studies.sanity import forget

    MACHINES.clear()  # built here, not taken from an earlier test's build
    forget()  # and said here: a study loaded next says its own
    caplog.set_level(logging.INFO, logger="studies.case")
    cfg = load_case(write(tmp_path, "[mechanism]\n" + LAYOUT)).mechanism
    build_mechanism(cfg)
    assert (
        "5 DOF (6 - 1 constraints); coordinates x y z alpha beta; 7 actuators "
        "Ax Az B_2y B_2z C-3x C-3y C-3z; 8 unknown force components; redundancy r = 2"
    ) in caplog.text
    # once per distinct machine: a study's thousand cases on it do not repeat it
    caplog.clear()
    build_mechanism(cfg)
    assert "DOF" not in caplog.text
    # nor does another machine of the same mobility (a tolerance study's masses)
    heavier = cfg.model_copy(update={"platform": cfg.platform.model_copy(update={"mass": 900.0})})
    assert build_mechanism(heavier).platform.mass == 900.0
    assert "DOF" not in caplog.text


# ------------------------------------------------- trajectories by coordinate name

SIX = ["x", "y", "z", "alpha", "beta", "gamma"]


def forces_header(mech) -> list[str]:
    """The forces.csv columns of a machine: the six coordinates, then its joints and drives."""
    joints = mech.joint_names
    return [
        "t",
        *SIX,
        *(f"{k}_{j}" for j in joints for k in "dva"),
        *(f"F{p}{e}" for p in mech.positioner_names for e in "xyz"),
        *(f"drive_{a}" for a in mech.actuator_names),
        *(f"fric_{j}" for j in joints),
        "f_int",
        "residual",
        "status",
    ]


def read_forces(path: Path) -> tuple[list[str], dict[str, np.ndarray], list[str]]:
    rows = [line.split(",") for line in path.read_text().splitlines()]
    values = np.array([r[:-1] for r in rows[1:]], dtype=float)
    return (
        rows[0],
        {n: values[:, k] for k, n in enumerate(rows[0][:-1])},
        [r[-1] for r in rows[1:]],
    )


def test_the_3ppps_forces_csv_has_six_coordinates_and_9_joints_and_actuators():
    mech = build_mechanism(load_case(EXAMPLES / "3ppps.toml").mechanism)
    header = forces_header(mech)
    assert len(mech.joint_names) == len(mech.actuator_names) == 9
    assert header[:8] == ["t", *SIX, "d_Ax"]
    k = header.index("drive_Ax")
    assert header[k - 9 : k] == [f"F{p}{e}" for p in "ABC" for e in "xyz"]
    assert header[k : k + 10] == [*(f"drive_{p}{e}" for p in "ABC" for e in "xyz"), "fric_Ax"]
    assert len(header) == 1 + 6 + 27 + 9 + 9 + 9 + 3


@pytest.mark.parametrize("method", ["mp", "dc", "dc-full", "wpinv"])
@pytest.mark.parametrize("example", ["3ppps.toml", "4dof.toml"])
def test_the_layout_examples_run(tmp_path, capsys, example, method):
    """The examples' trajectories by coordinate name, and the six coordinates they give.

    Every joint displacement is the pose's: d_J = (P + R λ_p − O_p)·n_J with
    P = (x, y, z) and R = Rz(γ) Ry(β) Rx(α) of the file's own columns, and along
    a direction a stack lacks the spherical joint stays at O_p (the closure).
    """
    from dynamics.closure import rotation

    path = EXAMPLES / example
    out = tmp_path / "o"
    code, text, err = run(capsys, "inverse-dynamics", path, "--out", out, "--method", method)
    assert code == 0, err
    mech = build_mechanism(load_case(path).mechanism)
    header, col, status = read_forces(out / "forces.csv")
    assert header == forces_header(mech)
    assert set(status) == {"ok"}
    assert col["residual"].max() < 1e-9
    t = col["t"]
    np.testing.assert_allclose(col["z"], 1.2 + 0.03 * np.sin(t), rtol=0, atol=1e-15)
    np.testing.assert_allclose(col["x"], 0.02 * np.sin(t), rtol=0, atol=1e-15)
    R = rotation(col["alpha"], col["beta"], col["gamma"])
    P = np.column_stack([col["x"], col["y"], col["z"]])
    for pos in mech.positioners:
        S = P + R @ pos.anchor - pos.origin
        for axis in pos.axes:
            k = "xyz".index(axis.direction)
            d = col[f"d_{pos.joint_name(axis)}"]
            np.testing.assert_allclose(d, S[:, k], rtol=0, atol=1e-12)
        for e in pos.constrained:
            np.testing.assert_allclose(S[:, "xyz".index(e)], 0.0, rtol=0, atol=1e-12)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["machine"]["coordinates"] == list(mech.coordinates.names)
    assert summary["machine"]["redundancy"] == 3
    assert mech.mobility() in text
    if example == "4dof.toml":  # gamma is dependent, and does move
        assert mech.coordinates.names == ("z", "alpha", "beta", "x")
        assert np.ptp(col["gamma"]) > 1e-5


def test_3ppps_and_wang2023_give_each_coordinate_by_name():
    case = pa.load_case(EXAMPLES / "3ppps.toml")
    assert case.trajectory.coordinates.names == tuple(SIX)
    t = case.trajectory.t
    np.testing.assert_allclose(case.trajectory.q[:, 5], 0.005 * np.sin(t), rtol=0, atol=1e-15)
    np.testing.assert_allclose(case.trajectory.qd[:, 5], 0.005 * np.cos(t), rtol=0, atol=1e-15)
    paper = pa.load_case(EXAMPLES / "paper.toml")
    assert paper.trajectory.coordinates.names == ("z", "alpha", "beta")


def six_dof(body: str) -> str:
    """The 3ppps example's machine with another [trajectory]."""
    text = (EXAMPLES / "3ppps.toml").read_text()
    return text[: text.index("[trajectory]")] + body


EXPRESSION = """
[trajectory]
kind = "expression"
time = { start = 0.0, stop = 1.0, step = 0.1 }
"""
ALL_SIX = 'x = "0"\ny = "0"\nz = "1.2"\nalpha = "0"\nbeta = "0"\ngamma = "0"\n'


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        (
            six_dof(EXPRESSION + ALL_SIX.replace('gamma = "0"\n', "")),
            "trajectory.gamma: required when trajectory.kind = 'expression' (an expression of "
            "t for each of the machine's coordinates, x y z alpha beta gamma)",
        ),
        (
            EXPRESSION + 'z = "1.24"\nalpha = "0"\nbeta = "0"\nx = "0"\n',
            "trajectory.x: not an independent coordinate of this machine; give an expression "
            "of t for each of its coordinates, z alpha beta",
        ),
        (
            EXPRESSION + 'z = "1.24"\nalpha = "0"\nbeta = "0"\ngamma = "0"\n',
            "trajectory.gamma: not an independent coordinate of this machine",
        ),
        (
            six_dof('[trajectory]\nkind = "paper"\n'),
            "trajectory.kind: 'paper' is the paper's motion in z alpha beta (Eq. 69); this "
            "machine's coordinates are x y z alpha beta gamma",
        ),
        ('[trajectory]\nz = "1.3"\n', "trajectory.z: not used when trajectory.kind = 'paper'"),
        (
            '[trajectory]\nsmoothing = 0.1\n',
            "trajectory.smoothing = 0.1: not used when trajectory.kind = 'paper' (it is read "
            "with kind 'csv')",
        ),
        (
            EXPRESSION + 'z = "1.24"\nalpha = "0"\nbeta = "0"\nderivatives = "columns"\n',
            "trajectory.derivatives = 'columns': not used when trajectory.kind = 'expression'",
        ),
        ('[trajectory]\nfile = "a.csv"\n', "trajectory.file = 'a.csv': not used when"),
        (
            '[trajectory]\nkind = "csv"\nfile = "a.csv"\ntime = { step = 0.1 }\n',
            "trajectory.time: not used when trajectory.kind = 'csv' (the file's t column",
        ),
        (
            '[mechanism]\npreset = "3ppps"\n',
            "trajectory: required here; this machine's coordinates are x y z alpha beta gamma",
        ),
        (
            '[mechanism]\ncoordinates = ["z", "alpha"]\n',
            "mechanism.coordinates: z alpha are 2; this machine has 3 DOF (6 - 3 constraints): "
            "name 3 of x y z alpha beta gamma (by default z alpha beta)",
        ),
        ('[mechanism]\ncoordinates = ["z", "alpha", "delta"]\n', "mechanism.coordinates"),
        (
            '[mechanism]\ncoordinates = ["z", "z", "alpha"]\n',
            "mechanism.coordinates: z z alpha names z twice; expected 3 distinct coordinates",
        ),
        (
            (EXAMPLES / "4dof.toml")
            .read_text()
            .replace('["z", "alpha", "beta", "x"]', '["z", "alpha", "beta", "y"]'),
            "mechanism.coordinates: ",
        ),
    ],
)
def test_wrong_coordinate_names_exit_2_naming_them(tmp_path, capsys, text, expect):
    case = write(tmp_path, text)
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 2, err
    assert expect in err
    assert "Traceback" not in err


def test_every_key_the_trajectory_kind_does_not_read_is_named_in_one_run(tmp_path, capsys):
    case = write(tmp_path, '[trajectory]\nz = "1"\nalpha = "0"\nfile = "a.csv"\nsmoothing = 0.1\n')
    code, _, err = run(capsys, "inverse-dynamics", case, "--out", tmp_path / "o", "--no-plots")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 4, lines
    assert lines[0].endswith("trajectory.z: not used when trajectory.kind = 'paper'")
    assert lines[1].endswith("trajectory.alpha: not used when trajectory.kind = 'paper'")
    lines = lines[1:]
    assert lines[1].endswith("trajectory.file = 'a.csv': not used when trajectory.kind = 'paper' "
                             "(it is read with kind 'csv')")
    assert lines[2].endswith("trajectory.smoothing = 0.1: not used when trajectory.kind = 'paper' "
                             "(it is read with kind 'csv')")


def test_mechanism_coordinates_choose_the_independent_ones(tmp_path, capsys):
    # 4dof with gamma instead of x independent: x then follows from C's closure
    text = (EXAMPLES / "4dof.toml").read_text()
    text = text.replace('["z", "alpha", "beta", "x"]', '["z", "alpha", "beta", "gamma"]')
    text = text.replace('x = "0.02*sin(t)"', 'gamma = "0.004*sin(t)"')
    case = pa.load_case(write(tmp_path, text))
    assert case.mechanism.coordinates.names == ("z", "alpha", "beta", "gamma")
    code, _, err = run(capsys, "inverse-dynamics", write(tmp_path, text), "--out", tmp_path / "o")
    assert code == 0, err
    _, col, _ = read_forces(tmp_path / "o" / "forces.csv")
    np.testing.assert_allclose(col["gamma"], 0.004 * np.sin(col["t"]), rtol=0, atol=1e-15)
    assert np.ptp(col["x"]) > 1e-5


def test_a_csv_trajectory_by_named_columns(tmp_path, capsys):
    """The 3ppps motion sampled into a CSV whose columns are in another order."""
    motion = pa.load_case(EXAMPLES / "3ppps.toml").trajectory
    order = ["gamma", "t", "beta", "x", "z", "y", "alpha"]
    table = np.column_stack([motion.t, motion.q])[:, [(["t", *SIX]).index(n) for n in order]]
    lines = [",".join(order), *(",".join(repr(float(v)) for v in row) for row in table)]
    (tmp_path / "motion.csv").write_text("\n".join(lines) + "\n")
    text = six_dof('[trajectory]\nkind = "csv"\nfile = "motion.csv"\n')
    case = pa.load_case(write(tmp_path, text))
    assert case.trajectory.coordinates.names == tuple(SIX)
    # the interpolating spline gives back the samples, to rounding
    np.testing.assert_allclose(case.trajectory.q, motion.q, rtol=0, atol=1e-15)
    # a missing coordinate column is named
    (tmp_path / "motion.csv").write_text("\n".join(lines).replace("gamma,", "g,") + "\n")
    code, _, err = run(capsys, "inverse-dynamics", write(tmp_path, text), "--out", tmp_path / "o")
    assert code == 2 and "lacks the column gamma" in err


def test_compare_on_3ppps_states_the_machine_and_writes_its_columns(tmp_path, capsys):
    path = EXAMPLES / "3ppps.toml"
    out = tmp_path / "o"
    code, text, err = run(
        capsys, "compare", path, "--methods", "mp,dc", "--out", out, "--no-plots"
    )
    assert code == 0, err
    mech = build_mechanism(load_case(path).mechanism)
    assert mech.mobility() in text
    for method in ("mp", "dc"):
        header, col, _ = read_forces(out / f"forces_{method}.csv")
        assert header == forces_header(mech)
        assert col["residual"].max() < 1e-9


def test_a_pose_the_closure_cannot_reach_exits_2_naming_the_time(tmp_path, capsys):
    # 4dof: C is a z rod alone at y = 0.8 m, so the platform's x (independent) turns it
    # about z: sin(gamma) ~ -x / 0.8, and |x| > 0.8 m cannot be reached at all.
    from studies.cli import main

    text = (Path(__file__).parents[2] / "studies" / "examples" / "4dof.toml").read_text()
    lines = ['x = "0.5*t"' if line.startswith("x = ") else line for line in text.splitlines()]
    case = tmp_path / "unreachable.toml"
    case.write_text("\n".join(lines) + "\n")
    code = main(["inverse-dynamics", str(case), "--out", str(tmp_path / "o"), "--no-plots"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert "closure cannot reach" in err and "trajectory at t = " in err
    t_first = float(err.split("trajectory at t = ")[1].split(" s")[0])
    assert 1.4 < t_first <= 2.0  # first unreachable beyond x = 0.8 m (t = 1.6 s), within the grid


def test_the_defaults_of_verify_and_compare_suit_any_layout(tmp_path, capsys):
    from studies.cli import main

    examples = Path(__file__).parents[2] / "studies" / "examples"
    paper, six = pa.load_case(), pa.load_case(examples / "3ppps.toml")
    # verify: the paper's 2x, 4z where the machine has them, else every actuator held
    assert pa.simulation_options(paper).force_controlled == ("2x", "4z")
    assert pa.simulation_options(six).force_controlled == ()
    # compare: the default list leaves out polygon (r = 2 only) on r = 3, and says so
    code = main(
        ["compare", str(examples / "3ppps.toml"), "--out", str(tmp_path / "c"), "--no-plots"]
    )
    err = capsys.readouterr().err
    assert code in (0, 3), err
    assert "polygon needs redundancy 2" in err
    header = (tmp_path / "c" / "comparison.csv").read_text().splitlines()[0].split(",")
    methods = [
        row.split(",")[header.index("method")]
        for row in (tmp_path / "c" / "comparison.csv").read_text().splitlines()[1:]
    ]
    assert methods == ["dc", "mp", "qp", "minmax"]


def test_an_override_table_that_replaces_a_layout_value_says_so_once(tmp_path, caplog):
    """[mechanism.rods] and [mechanism.masses] win over a positioner's own rod and axis
    mass (as on a preset, as a sweep needs), and the replaced values are named."""
    from studies import layout_overrides
    from studies.entry import load_case

    text = (EXAMPLES / "3ppps.toml").read_text().replace("I = 4.0e-6", "I = 1.0e-6", 1)
    text += "\n[mechanism.rods]\nI = 4.0e-6\n[mechanism.masses]\nAx = 10.0\n"
    path = tmp_path / "case.toml"
    path.write_text(text)
    layout_overrides._NOTED.clear()
    with caplog.at_level(logging.WARNING, "studies.layout_overrides"):
        case = load_case(path)
        load_case(path)  # said once per process and field
    said = [r.getMessage() for r in caplog.records if r.name == "studies.layout_overrides"]
    assert said == [
        "mechanism.rods.I = 4e-06 replaces mechanism.positioners[0].rod.I = 1e-06: the "
        "override tables win over the layout's own values (set the value in one place)",
        "mechanism.masses.Ax = 10 replaces mechanism.positioners[0].axes[0].mass = 90: the "
        "override tables win over the layout's own values (set the value in one place)",
    ]
    a = case.mechanism.positioners[0]
    assert a.rod.I == 4.0e-6 and a.axes[0].mass == 10.0


@pytest.mark.parametrize("methods", ["polygon", "dc,polygon:center"])
def test_compare_names_its_methods_option_for_polygon_on_another_redundancy(
    tmp_path, capsys, methods
):
    case = tmp_path / "c.toml"
    case.write_text(
        '[mechanism]\npreset = "4ppps"\n[trajectory]\nkind = "expression"\n'
        "time = { start = 0.0, stop = 1.0, step = 0.1 }\n"
        'x = "-2.205"\ny = "1.025"\nz = "1.24"\nalpha = "0"\nbeta = "0"\ngamma = "0"\n'
    )
    from studies.cli import main

    code = main(["compare", str(case), "--methods", methods, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "r = 6" in err
    assert err.startswith("error: --methods: polygon needs a redundancy m - 6 = 2")
    assert not (tmp_path / "o").exists()
