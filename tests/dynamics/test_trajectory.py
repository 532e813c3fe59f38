"""Tests for dynamics.trajectory: time grids, formula and CSV trajectories."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from dynamics.pose import Z_ALPHA_BETA, PoseCoordinates
from dynamics.trajectory import (
    MAX_SAMPLES,
    PAPER_ALPHA,
    PAPER_BETA,
    PAPER_Z,
    Trajectory,
    paper_trajectory,
    time_grid,
    trajectory_from_expressions,
    trajectory_from_formulas,
)
from dynamics.trajectory_csv import read_csv_motion, trajectory_from_csv
from posture_align.errors import ConfigError

Array = NDArray[np.float64]

# Formula trajectories are exact to rounding of values of order 1.
EXACT = 1e-14


# --------------------------------------------------------------------------- time_grid


@pytest.mark.parametrize(
    ("start", "stop", "step", "count"),
    [
        (0.0, 20.0, 0.01, 2001),
        (0.0, 1.0, 0.1, 11),
        (1.5, 2.5, 0.25, 5),
        (-1.0, 1.0, 2.0, 2),
        (0.0, 0.3, 0.1, 4),  # 0.3 / 0.1 = 2.9999999999999996: integral within 1e-9
    ],
)
def test_time_grid_includes_stop_on_the_grid(
    start: float, stop: float, step: float, count: int
) -> None:
    t = time_grid(start, stop, step)
    assert t.shape == (count,)
    assert t[0] == start and t[-1] == stop
    np.testing.assert_allclose(np.diff(t), step, rtol=1e-9)


def test_time_grid_stops_at_the_last_whole_step() -> None:
    t = time_grid(0.0, 1.0, 0.3)
    np.testing.assert_allclose(t, [0.0, 0.3, 0.6, 0.9], rtol=0, atol=1e-15)


def test_time_grid_does_not_accumulate_rounding() -> None:
    t = time_grid(0.0, 1000.0, 0.001)
    assert t.size == 1_000_001 and t[-1] == 1000.0
    np.testing.assert_allclose(t, np.arange(t.size) * 0.001, rtol=1e-15, atol=1e-12)


@pytest.mark.parametrize(
    ("start", "stop", "step", "text"),
    [
        (np.nan, 1.0, 0.1, "start = nan"),
        (0.0, np.inf, 0.1, "stop = inf"),
        (0.0, 1.0, np.nan, "step = nan"),
        (0.0, 1.0, "a", "step = 'a'"),
        (0.0, 1.0, True, "step = True"),
        (0.0, 1.0, 0.0, "step = 0.0"),
        (0.0, 1.0, -0.1, "step = -0.1"),
        (1.0, 1.0, 0.1, "stop = 1.0"),
        (2.0, 1.0, 0.1, "stop = 1.0"),
        (0.0, 1.0, 2.0, "at least 2 samples"),
        (0.0, 1.0, 1e-8, f"at most {MAX_SAMPLES}"),
        (0.0, 1.0, 1e-300, f"at most {MAX_SAMPLES}"),
    ],
)
def test_time_grid_errors_name_field_and_value(
    start: float, stop: float, step: float, text: str
) -> None:
    with pytest.raises(ConfigError) as info:
        time_grid(start, stop, step, field="plan.time")
    message = str(info.value)
    assert message.startswith("plan.time: ") and text in message


# --------------------------------------------------------------------------- expressions


def test_paper_trajectory_matches_eq_69_and_its_derivatives() -> None:
    assert (PAPER_Z, PAPER_ALPHA, PAPER_BETA) == ("1.240 + 0.060*sin(t)", "t/300", "t/600")
    trajectory = paper_trajectory()
    t = trajectory.t
    assert trajectory.n == 2001 and t[0] == 0.0 and t[-1] == 20.0
    ones = np.ones_like(t)
    expected_q = np.column_stack([1.24 + 0.06 * np.sin(t), t / 300, t / 600])
    expected_qd = np.column_stack([0.06 * np.cos(t), ones / 300, ones / 600])
    expected_qdd = np.column_stack([-0.06 * np.sin(t), 0 * t, 0 * t])
    np.testing.assert_allclose(trajectory.q, expected_q, rtol=0, atol=EXACT)
    np.testing.assert_allclose(trajectory.qd, expected_qd, rtol=0, atol=EXACT)
    np.testing.assert_allclose(trajectory.qdd, expected_qdd, rtol=0, atol=EXACT)
    assert trajectory.q[0, 0] == pytest.approx(1.24)  # the home pose of MODEL.md §1


def test_paper_trajectory_step() -> None:
    assert paper_trajectory(step=0.5).n == 41


def test_trajectory_arrays_are_read_only() -> None:
    trajectory = paper_trajectory(step=1.0)
    for array in (trajectory.t, trajectory.q, trajectory.qd, trajectory.qdd):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0.0


def test_expression_trajectory_derivatives_are_consistent_with_differences() -> None:
    t = np.linspace(0.0, 2.0, 2001)
    trajectory = trajectory_from_expressions(t, "1 + 0.1*t**3", "0.01*cos(2*t)", "exp(-t)/50")
    h = t[1] - t[0]
    # Central differences of q and qd agree with qd and qdd to O(h^2).
    qd_fd = (trajectory.q[2:] - trajectory.q[:-2]) / (2 * h)
    qdd_fd = (trajectory.qd[2:] - trajectory.qd[:-2]) / (2 * h)
    np.testing.assert_allclose(qd_fd, trajectory.qd[1:-1], rtol=0, atol=1e-6)
    np.testing.assert_allclose(qdd_fd, trajectory.qdd[1:-1], rtol=0, atol=1e-6)


@pytest.mark.parametrize(
    ("t", "z", "alpha", "beta", "text"),
    [
        ([0.0], "1", "0", "0", "traj.time: shape (1,)"),
        ([0.0, 1.0, 1.0], "1", "0", "0", "traj.time: sample 2"),
        ([0.0, np.nan], "1", "0", "0", "traj.time: sample 1 is nan"),
        ([0.0, 1.0], "1", "alpha", "0", "traj.alpha: 'alpha' uses 'alpha'"),
        ([0.0, 1.0], "1", "0", "log(t)", "traj.beta: 'log(t)' is not finite at t = 0"),
        ([0.0, 1.0], "sin(t", "0", "0", "traj.z: 'sin(t' is not a valid expression"),
    ],
)
def test_expression_trajectory_errors(
    t: list[float], z: str, alpha: str, beta: str, text: str
) -> None:
    with pytest.raises(ConfigError) as info:
        trajectory_from_expressions(t, z, alpha, beta, field="traj")
    assert str(info.value).startswith(text)


def test_from_arrays_checks_shapes_and_values() -> None:
    t = [0.0, 1.0]
    good = np.zeros((2, 3))
    assert Trajectory.from_arrays(t, good, good, good).n == 2
    with pytest.raises(ConfigError, match=r"trajectory\.qd: shape \(2, 2\); expected \(2, 3\)"):
        Trajectory.from_arrays(t, good, np.zeros((2, 2)), good)
    bad = good.copy()
    bad[1, 2] = np.inf
    with pytest.raises(ConfigError, match=r"trajectory\.qdd: sample 1"):
        Trajectory.from_arrays(t, good, good, bad)


# --------------------------------------------------------------------------- CSV


def _smooth(t: Array) -> tuple[Array, Array, Array]:
    """A smooth motion and its exact first and second derivatives, shape (n, 3) each."""
    q = np.column_stack(
        [1.2 + 0.05 * np.sin(t), 0.01 * np.cos(0.7 * t), 0.02 * np.sin(0.3 * t) + 0.001 * t]
    )
    qd = np.column_stack(
        [0.05 * np.cos(t), -0.007 * np.sin(0.7 * t), 0.006 * np.cos(0.3 * t) + 0.001]
    )
    qdd = np.column_stack(
        [-0.05 * np.sin(t), -0.0049 * np.cos(0.7 * t), -0.0018 * np.sin(0.3 * t)]
    )
    return q, qd, qdd


def _write_csv(path: Path, t: Array, q: Array) -> Path:
    """Write columns in a shuffled order with an extra column the reader must ignore."""
    lines = ["beta, note ,T,alpha,z"]
    lines += [
        f"{b:.17g},x,{tt:.17g},{a:.17g},{z:.17g}" for tt, (z, a, b) in zip(t, q, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n\n")
    return path


def _interior_errors(tmp_path: Path, count: int) -> tuple[float, float, float]:
    t = np.linspace(0.0, 10.0, count)
    q, qd, qdd = _smooth(t)
    trajectory = trajectory_from_csv(_write_csv(tmp_path / f"{count}.csv", t, q))
    np.testing.assert_array_equal(trajectory.t, t)
    inside = (t > 1.0) & (t < 9.0)
    return (
        float(np.max(np.abs(trajectory.q - q))),
        float(np.max(np.abs(trajectory.qd - qd)[inside])),
        float(np.max(np.abs(trajectory.qdd - qdd)[inside])),
    )


def test_csv_round_trip_recovers_exact_derivatives(tmp_path: Path) -> None:
    q_error, qd_error, qdd_error = _interior_errors(tmp_path, 101)
    # The interpolating spline reproduces the samples; a quintic's derivative
    # errors are O(h^5) and O(h^4) (h = 0.1 s here) away from the ends.
    assert q_error < 1e-15
    assert qd_error < 1e-9
    assert qdd_error < 1e-7


def test_csv_spline_error_falls_with_refinement(tmp_path: Path) -> None:
    coarse = _interior_errors(tmp_path, 51)
    fine = _interior_errors(tmp_path, 101)
    finer = _interior_errors(tmp_path, 201)
    # Halving h divides the q'' error by about 2^4 = 16 for a quintic.
    assert fine[2] < coarse[2] / 8 and finer[2] < fine[2] / 8
    assert fine[1] < coarse[1] / 8 and finer[1] < fine[1] / 8


@pytest.mark.parametrize("degree", [1, 3, 5])
def test_csv_spline_reproduces_polynomials_of_its_degree(tmp_path: Path, degree: int) -> None:
    # 2 rows -> linear, 4 rows -> cubic, 6 rows -> quintic: each exact for its degree.
    t = np.linspace(0.0, 1.0, degree + 1)
    p = np.polynomial.Polynomial(np.arange(1.0, degree + 2.0) / 10)
    q = np.column_stack([p(t), 2 * p(t), -p(t)])
    trajectory = trajectory_from_csv(_write_csv(tmp_path / "p.csv", t, q))
    scale = np.array([1.0, 2.0, -1.0])
    np.testing.assert_allclose(trajectory.q, q, atol=1e-13)
    np.testing.assert_allclose(trajectory.qd, p.deriv(1)(t)[:, None] * scale, atol=1e-11)
    np.testing.assert_allclose(trajectory.qdd, p.deriv(2)(t)[:, None] * scale, atol=1e-9)


def test_csv_smoothing_spline_reduces_noise(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 10.0, 201)
    q, qd, _ = _smooth(t)
    path = _write_csv(tmp_path / "noisy.csv", t, q + rng.normal(0.0, 1e-5, q.shape))
    inside = (t > 1.0) & (t < 9.0)
    interpolated = trajectory_from_csv(path)
    smoothed = trajectory_from_csv(path, smoothing=1e-3)
    interpolated_error = np.max(np.abs(interpolated.qd - qd)[inside])
    smoothed_error = np.max(np.abs(smoothed.qd - qd)[inside])
    assert smoothed_error < interpolated_error / 5


@pytest.mark.parametrize("smoothing", [-1.0, np.nan, np.inf, "1", True])
def test_csv_bad_smoothing(tmp_path: Path, smoothing: object) -> None:
    t = np.linspace(0.0, 1.0, 10)
    path = _write_csv(tmp_path / "s.csv", t, _smooth(t)[0])
    with pytest.raises(ConfigError, match=r"^trajectory\.smoothing = "):
        trajectory_from_csv(path, smoothing=smoothing)  # type: ignore[arg-type]


def test_csv_smoothing_needs_five_rows(tmp_path: Path) -> None:
    t = np.linspace(0.0, 1.0, 4)
    path = _write_csv(tmp_path / "s.csv", t, _smooth(t)[0])
    with pytest.raises(ConfigError, match="smoothing needs at least 5"):
        trajectory_from_csv(path, smoothing=0.1)


@pytest.mark.parametrize(
    ("content", "text"),
    [
        ("", "is empty"),
        ("t,z,alpha\n0,1,0\n1,1,0\n", "lacks the column beta"),
        ("t,z,alpha,beta\n", "has 0 data rows"),
        ("t,z,alpha,beta\n0,1,0,0\n", "has 1 data row;"),
        ("t,z,alpha,beta\n0,1,0,0\n1,abc,0,0\n", "line 3: z = 'abc'; expected a number"),
        ("t,z,alpha,beta\n0,1,0,0\n1,1,nan,0\n", "line 3: alpha = 'nan'; expected a finite"),
        ("t,z,alpha,beta\n0,1,0,0\n1,1,0\n", "line 3: beta = ''"),
        (
            "t,z,alpha,beta\n0,1,0,0\n\n1,1,0,0\n1,1,0,0\n",
            "line 5: t = 1.0 s is not after 1.0 s on line 4",
        ),
        ("t,z,alpha,beta\n2,1,0,0\n1,1,0,0\n", "line 3: t = 1.0 s is not after 2.0 s on line 2"),
    ],
)
def test_csv_errors_name_the_problem(tmp_path: Path, content: str, text: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(ConfigError) as info:
        trajectory_from_csv(path, field="run.trajectory")
    message = str(info.value)
    assert message.startswith("run.trajectory: ") and str(path) in message
    assert text in message


def test_csv_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"trajectory\.file: .*missing\.csv.* cannot be read"):
        trajectory_from_csv(tmp_path / "missing.csv")


def test_formulas_by_coordinate_name_are_the_expressions():
    t = np.linspace(0.0, 2.0, 5)
    formulas = {"beta": "t/600", "z": "1.24 + 0.06*sin(t)", "alpha": "t/300"}
    by_name = trajectory_from_formulas(t, formulas)
    by_position = trajectory_from_expressions(
        t, formulas["z"], formulas["alpha"], formulas["beta"]
    )
    assert by_name.coordinates is Z_ALPHA_BETA
    for name in ("t", "q", "qd", "qdd"):
        np.testing.assert_array_equal(getattr(by_name, name), getattr(by_position, name))
    with pytest.raises(ConfigError, match="expected one for each of z alpha beta"):
        trajectory_from_formulas(t, {"z": "1.24", "alpha": "0"})
    with pytest.raises(ConfigError, match="expected one for each of z alpha beta"):
        trajectory_from_formulas(t, {**formulas, "gamma": "0"})


SIX = PoseCoordinates(("x", "y", "z", "alpha", "beta", "gamma"))
SIX_FORMULAS = {
    "x": "0.02*sin(t)",
    "y": "0.01*(1 - cos(t))",
    "z": "1.2 + 0.03*sin(t)",
    "alpha": "t/400",
    "beta": "t/800",
    "gamma": "0.005*sin(t)",
}


def test_expressions_of_any_coordinates_by_name_or_in_order():
    t = np.linspace(0.0, 2.0, 9)
    by_name = trajectory_from_expressions(t, coordinates=SIX, **SIX_FORMULAS)
    in_order = trajectory_from_expressions(t, *SIX_FORMULAS.values(), coordinates=SIX)
    assert by_name.coordinates is SIX and by_name.q.shape == (9, 6)
    for name in ("q", "qd", "qdd"):
        np.testing.assert_array_equal(getattr(by_name, name), getattr(in_order, name))
    # gamma = 0.005 sin t, exactly differentiated
    np.testing.assert_allclose(by_name.q[:, 5], 0.005 * np.sin(t), rtol=0, atol=EXACT)
    np.testing.assert_allclose(by_name.qd[:, 5], 0.005 * np.cos(t), rtol=0, atol=EXACT)
    np.testing.assert_allclose(by_name.qdd[:, 5], -0.005 * np.sin(t), rtol=0, atol=EXACT)
    # the paper's keys keep working, by name and in order
    paper = trajectory_from_expressions(t, z=PAPER_Z, alpha=PAPER_ALPHA, beta=PAPER_BETA)
    np.testing.assert_array_equal(
        paper.q, trajectory_from_expressions(t, PAPER_Z, PAPER_ALPHA, PAPER_BETA).q
    )


@pytest.mark.parametrize(
    ("args", "kwargs", "message"),
    [
        (("0", "0", "0", "0"), {}, "4 expressions; expected one for each of z alpha beta"),
        (("1.2",), {"z": "1.2", "alpha": "0", "beta": "0"}, r"trajectory\.z: given twice"),
        ((), {"z": "1.2", "alpha": "0"}, r"no formula for beta\); expected one for each"),
        (
            ("1.2", "0", "0"),
            {"gamma": "0"},
            r"gamma not among the coordinates\); expected one for each of z alpha beta",
        ),
    ],
)
def test_expressions_name_a_wrong_coordinate(args, kwargs, message):
    with pytest.raises(ConfigError, match=message):
        trajectory_from_expressions(np.linspace(0.0, 1.0, 3), *args, **kwargs)


def test_csv_columns_by_coordinate_name_in_any_order(tmp_path: Path) -> None:
    t = np.linspace(0.0, 2.0, 21)
    exact = trajectory_from_expressions(t, coordinates=SIX, **SIX_FORMULAS)
    order = ["beta", "gamma", "t", "x", "alpha", "z", "y"]
    columns = {"t": t, **{n: exact.q[:, k] for k, n in enumerate(SIX.names)}}
    path = tmp_path / "six.csv"
    lines = [
        ",".join(order),
        *(",".join(repr(float(columns[n][i])) for n in order) for i in range(t.size)),
    ]
    path.write_text("\n".join(lines) + "\n")
    read = trajectory_from_csv(path, coordinates=SIX)
    assert read.coordinates is SIX
    np.testing.assert_allclose(read.q, exact.q, rtol=0, atol=EXACT)
    # a file without one of the machine's coordinates names it
    path.write_text("\n".join(lines).replace("gamma,", "g,") + "\n")
    with pytest.raises(ConfigError, match=r"lacks the column gamma"):
        trajectory_from_csv(path, coordinates=SIX)


# ----------------------------------------------------------- CSV derivative columns


def _write_with_rates(
    path: Path, t: Array, q: Array, qd: Array, qdd: Array, drop: str = ""
) -> Path:
    """A plan-like trajectory.csv: t, the coordinates and their _dot and _ddot columns."""
    names = ["t", "z", "alpha", "beta"]
    names += [f"{c}_dot" for c in names[1:4]] + [f"{c}_ddot" for c in names[1:4]]
    table = np.column_stack([t, q, qd, qdd])
    keep = [k for k, n in enumerate(names) if n != drop]
    lines = [",".join(names[k] for k in keep)]
    lines += [",".join(repr(float(row[k])) for k in keep) for row in table]
    path.write_text("\n".join(lines) + "\n")
    return path


def _jumping_rates(t: Array) -> tuple[Array, Array, Array]:
    """Exact piecewise-constant accelerations (as TOPPRA's) that no smooth spline follows."""
    qdd = np.column_stack([np.sign(np.sin(3.0 * t)), 0.5 * np.ones_like(t), np.cos(t)])
    qd = np.cumsum(qdd, axis=0) * 0.01
    q = np.cumsum(qd, axis=0) * 0.01
    return q, qd, qdd


def test_csv_auto_takes_the_file_rates_exactly(tmp_path: Path) -> None:
    t = np.linspace(0.0, 2.0, 201)
    q, qd, qdd = _jumping_rates(t)
    path = _write_with_rates(tmp_path / "plan.csv", t, q, qd, qdd)
    for derivatives in ("auto", "columns"):
        read = trajectory_from_csv(path, derivatives=derivatives)
        np.testing.assert_array_equal(read.q, q)
        np.testing.assert_array_equal(read.qd, qd)
        np.testing.assert_array_equal(read.qdd, qdd)
    # the spline through the same positions does not follow the jumps
    spline = trajectory_from_csv(path, derivatives="spline")
    np.testing.assert_allclose(spline.q, q, rtol=0, atol=1e-15)
    assert np.max(np.abs(spline.qdd - qdd)) > 0.1


def test_csv_smoothing_fits_a_spline_even_with_rate_columns(tmp_path: Path) -> None:
    t = np.linspace(0.0, 2.0, 201)
    q, qd, qdd = _jumping_rates(t)
    path = _write_with_rates(tmp_path / "plan.csv", t, q, qd, qdd)
    smoothed = trajectory_from_csv(path, smoothing=1e-6)
    assert np.max(np.abs(smoothed.qdd - qdd)) > 0.1
    with pytest.raises(ConfigError, match=r"derivatives = 'columns'.*smoothing.*one of the two"):
        trajectory_from_csv(path, smoothing=1e-6, derivatives="columns")


def test_csv_partial_rate_columns(tmp_path: Path) -> None:
    t = np.linspace(0.0, 2.0, 201)
    q, qd, qdd = _jumping_rates(t)
    path = _write_with_rates(tmp_path / "part.csv", t, q, qd, qdd, drop="beta_ddot")
    # auto falls back to the spline when a column is missing
    auto = trajectory_from_csv(path)
    spline = trajectory_from_csv(path, derivatives="spline")
    np.testing.assert_array_equal(auto.qdd, spline.qdd)
    with pytest.raises(ConfigError, match=r"needs the column beta_ddot; expected <coord"):
        trajectory_from_csv(path, derivatives="columns")
    with pytest.raises(ConfigError, match=r"derivatives = 'both'; expected 'auto'"):
        trajectory_from_csv(path, derivatives="both")


def test_csv_a_column_named_twice_is_refused(tmp_path: Path) -> None:
    t = np.linspace(0.0, 2.0, 21)
    q, qd, qdd = _jumping_rates(t)
    path = _write_with_rates(tmp_path / "plan.csv", t, q, qd, qdd)
    lines = path.read_text().splitlines()
    # a second z_ddot in another case (names are compared in lower case)
    path.write_text("\n".join([lines[0] + ",Z_DDOT", *(r + ",0.0" for r in lines[1:])]) + "\n")
    with pytest.raises(ConfigError, match=r"column 'z_ddot' appears 2 times \(columns 8, 11"):
        trajectory_from_csv(path)
    # the spline reads no rate column: the duplicate does not matter to it
    trajectory_from_csv(path, derivatives="spline")


def test_csv_a_bad_rate_cell_names_the_spline_as_the_way_out(tmp_path: Path) -> None:
    t = np.linspace(0.0, 2.0, 21)
    q, qd, qdd = _jumping_rates(t)
    qdd[5, 1] = np.nan
    path = _write_with_rates(tmp_path / "plan.csv", t, q, qd, qdd)
    with pytest.raises(ConfigError, match=r"line 7: alpha_ddot = 'nan'.*derivatives = 'spline'"):
        trajectory_from_csv(path)
    assert np.all(np.isfinite(trajectory_from_csv(path, derivatives="spline").qdd))


def test_csv_setting_messages_name_their_own_key(tmp_path: Path) -> None:
    path = tmp_path / "p.csv"
    with pytest.raises(ConfigError, match=r"^run\.trajectory\.smoothing = -1\.0; expected"):
        trajectory_from_csv(path, field="run.trajectory.file", smoothing=-1.0)
    with pytest.raises(ConfigError, match=r"^trajectory\.derivatives = 'columns' takes"):
        trajectory_from_csv(path, smoothing=0.1, derivatives="columns")


def test_csv_rates_that_are_not_used_or_do_not_fit_are_told(tmp_path: Path) -> None:
    t = np.linspace(0.0, 2.0, 201)
    q, qd, qdd = _jumping_rates(t)
    # rates that are those of the positions (accelerations that jump): nothing told
    assert read_csv_motion(_write_with_rates(tmp_path / "fits.csv", t, q, qd, qdd))[1] == []
    partial = _write_with_rates(tmp_path / "part.csv", t, q, qd, qdd, drop="beta_ddot")
    (note,) = read_csv_motion(partial)[1]
    assert "part.csv" in note and "not the file's z_dot" in note
    assert note.endswith("(the file lacks beta_ddot)")
    whole = _write_with_rates(tmp_path / "whole.csv", t, q, qd, qdd)
    (note,) = read_csv_motion(whole, smoothing=1e-6)[1]
    assert "(trajectory.smoothing = 1e-06 smooths the positions; set trajectory.deriv" in note
    assert read_csv_motion(whole, smoothing=1e-6, derivatives="spline")[1] == []


def _slowed(t: Array, qd: Array, qdd: Array) -> tuple[Array, Array, Array]:
    return t * 1.8, qd, qdd  # the times of a slower motion, the rates of the fast one


def _lagging(t: Array, qd: Array, qdd: Array) -> tuple[Array, Array, Array]:
    return t, np.roll(qd, 40, axis=0), qdd  # q̇ 0.4 s late


@pytest.mark.parametrize(
    ("change", "told"),
    [
        (
            lambda t, qd, qdd: (t, qd * [1e3, 1, 1], qdd),
            "z_dot does not fit z: integrated, it moves z 1e+03 times as far as the z column",
        ),
        (lambda t, qd, qdd: (t, qd * [1, 180 / np.pi, 1], qdd), "alpha_dot does not fit alpha"),
        (
            lambda t, qd, qdd: (t, qd * [1, 1, -1], qdd),
            "beta_dot does not fit beta: integrated, it moves beta the other way",
        ),
        (
            lambda t, qd, qdd: (t, qd, qdd * [1, 0, 1]),
            "alpha_ddot does not fit alpha_dot: the alpha_dot column changes by",
        ),
        (_slowed, "z_dot does not fit z: integrated, it moves z 1.8 times as far"),
        (_lagging, "does not fit"),
    ],
)
def test_csv_rates_of_another_unit_sign_time_or_shape_are_told(
    tmp_path: Path, change, told
) -> None:
    t = np.linspace(0.0, 4.0, 401)
    q = np.column_stack([1.24 + 0.05 * np.sin(t), 0.01 * t, 0.005 * np.sin(2 * t)])
    qd = np.column_stack([0.05 * np.cos(t), 0.01 + 0 * t, 0.01 * np.cos(2 * t)])
    qdd = np.column_stack([-0.05 * np.sin(t), 0 * t + 1e-9, -0.02 * np.sin(2 * t)])
    qdd[:, 1] = 0.0
    if told.startswith("alpha_ddot"):  # a coordinate that accelerates, its q̈ zeroed
        q[:, 1], qd[:, 1], qdd[:, 1] = 0.01 * t**2, 0.02 * t, 0.02
    t, qd, qdd = change(t, qd, qdd)
    notes = read_csv_motion(_write_with_rates(tmp_path / "bad.csv", t, q, qd, qdd))[1]
    assert len(notes) >= 1 and told in notes[0], notes
    assert "the file's rates are used as given" in notes[0]
    # one slip, one note: z_ddot is not judged against the z_dot told of
    if "z_dot does" in notes[0]:
        assert not any("z_ddot does not fit" in n for n in notes)


def test_csv_rates_told_in_none_of_the_plans_files(tmp_path: Path) -> None:
    t = np.linspace(0.0, 4.0, 401)
    q = np.column_stack([1.24 + 0.05 * np.sin(t), 0.01 * t, 0.005 * np.sin(2 * t)])
    qd = np.column_stack([0.05 * np.cos(t), 0.01 + 0 * t, 0.01 * np.cos(2 * t)])
    qdd = np.column_stack([-0.05 * np.sin(t), 0 * t, -0.02 * np.sin(2 * t)])
    assert read_csv_motion(_write_with_rates(tmp_path / "exact.csv", t, q, qd, qdd))[1] == []
    # a coordinate that moves 2 µrad in all: below what is judged
    q[:, 1], qd[:, 1] = 2e-6 * t / 4, 2e-6 / 4 + 0 * t
    qd[:, 1] *= 1.08  # as TOPPRA's steps may leave it
    assert read_csv_motion(_write_with_rates(tmp_path / "tiny.csv", t, q, qd, qdd))[1] == []


def test_csv_rates_of_coarse_still_or_noisy_files_are_not_told(tmp_path: Path) -> None:
    # a rest-to-rest quintic with exact rates on 6 rows; a coordinate standing still with
    # 1e-7 rad of noise; a moving one with 1 µrad of noise and finite-difference rates
    rng = np.random.default_rng(3)
    for rows in (3, 6, 11):  # 3: too few rows to judge
        t = np.linspace(0.0, 1.0, rows)
        u = t
        q = np.column_stack([1.24 + 0.1 * (10 * u**3 - 15 * u**4 + 6 * u**5), 0 * t, 0 * t])
        qd = np.column_stack([0.1 * (30 * u**2 - 60 * u**3 + 30 * u**4), 0 * t, 0 * t])
        qdd = np.column_stack([0.1 * (60 * u - 180 * u**2 + 120 * u**3), 0 * t, 0 * t])
        q[:, 1] += rng.normal(0.0, 1e-7, rows)
        path = _write_with_rates(tmp_path / f"coarse{rows}.csv", t, q, qd, qdd)
        assert read_csv_motion(path)[1] == [], rows
    t = np.linspace(0.0, 2.0, 201)
    q = np.column_stack([1.24 + 0.05 * np.sin(t), 0.01 * t, 0.005 * t**2])
    q += rng.normal(0.0, 1e-6, q.shape)
    qd = np.gradient(q, t, axis=0)
    qdd = np.gradient(qd, t, axis=0)
    assert read_csv_motion(_write_with_rates(tmp_path / "noisy.csv", t, q, qd, qdd))[1] == []


def test_csv_reader_logs_its_notes_at_every_call(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    t = np.linspace(0.0, 2.0, 201)
    q, qd, qdd = _jumping_rates(t)
    partial = _write_with_rates(tmp_path / "part.csv", t, q, qd, qdd, drop="beta_ddot")
    with caplog.at_level("WARNING", logger="dynamics.trajectory_csv"):
        trajectory_from_csv(partial)
        trajectory_from_csv(partial)
    assert [r.getMessage() for r in caplog.records] == read_csv_motion(partial)[1] * 2


# ------------------------------------------------- dependent coordinates against the closure


def _with_dependent(path: Path, shift: dict[str, float], bad: str = "") -> Path:
    """The paper's motion with x, y, gamma as the closure gives them, each moved by ``shift``."""
    from dynamics.presets import wang2023

    traj = paper_trajectory(0.5)  # 41 samples over 20 s
    pose = traj.coordinates.full_rates(traj.q, traj.qd, traj.qdd, wang2023().closure)[0]
    names = ["t", "x", "y", "z", "alpha", "beta", "gamma"]
    table = np.column_stack([traj.t, pose])
    for name, by in shift.items():
        table[:, names.index(name)] += by
    rows = [[repr(float(v)) for v in row] for row in table]
    if bad:  # a cell of a column that is never read
        rows[3][names.index(bad)] = "n/a"
    path.write_text("\n".join([",".join(names)] + [",".join(r) for r in rows]) + "\n")
    return path


def test_dependent_columns_are_compared_with_the_closure(tmp_path: Path) -> None:
    from dynamics.presets import wang2023

    closure = wang2023().closure
    # the paper machine's own x, y, gamma (as a plan's trajectory.csv has them): nothing said
    same = _with_dependent(tmp_path / "same.csv", {})
    assert read_csv_motion(same, closure=closure)[1] == []
    # another machine's motion: the columns that differ are named, with their gap and unit
    other = _with_dependent(tmp_path / "other.csv", {"x": 2e-3, "gamma": 0.01})
    motion, (note,) = read_csv_motion(other, closure=closure)
    assert "columns x, y, gamma are not read" in note
    assert "x by up to 0.002 m" in note and "gamma by up to 0.01 rad" in note
    assert "y by" not in note  # y agrees with the closure
    # the positions read are the file's z, alpha, beta all the same
    np.testing.assert_array_equal(motion.q, read_csv_motion(same)[0].q)
    # within 1e-5 of the column's magnitude (at least 1): not said — a file written with
    # 6 significant digits is off by up to 5e-6 of its values
    near = _with_dependent(tmp_path / "near.csv", {"y": 5e-6})
    assert read_csv_motion(near, closure=closure)[1] == []
    # the positions as written are compared, not a smoothing of them
    assert read_csv_motion(same, smoothing=1.0, closure=closure)[1] == []
    # without the closure nothing is compared
    assert read_csv_motion(other)[1] == []
    # a column never read may hold text: its other cells are compared
    broken = _with_dependent(tmp_path / "broken.csv", {"x": 2e-3}, bad="x")
    (note,) = read_csv_motion(broken, closure=closure)[1]
    assert "x by up to 0.002 m" in note
    text = _with_dependent(tmp_path / "text.csv", {}, bad="gamma")
    assert read_csv_motion(text, closure=closure)[1] == []
