import numpy as np
import pytest

from dynamics.limits import Limits
from planner.path import (
    check_path_strokes,
    joint_displacements,
    path_from_expressions,
    path_from_waypoints,
)
from posture_align.errors import ConfigError

# Central differences of a C2+ path: error O(h^2); h = 1e-5 on O(1) derivatives.
FD_TOL = 1e-6


def central(path, s, h=1e-5):
    lo, hi = path.evaluate(s - h), path.evaluate(s + h)
    return (hi.q - lo.q) / (2 * h), (hi.dq - lo.dq) / (2 * h)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 9])
def test_waypoint_spline_interpolates_and_is_smooth(rigid, n):
    rng = np.random.default_rng(n)
    pts = np.column_stack(
        [1.24 + 0.05 * rng.standard_normal(n), 0.01 * rng.standard_normal((n, 2))]
    )
    path = path_from_waypoints(pts, rigid)
    np.testing.assert_allclose(path.evaluate(path.knots).q, pts, atol=1e-12)
    assert path.knots[0] == 0.0 and path.knots[-1] == 1.0
    assert path.degree == min(5, n - 1)
    s = np.linspace(0.02, 0.98, 37)
    d1, d2 = central(path, s)
    p = path.evaluate(s)
    np.testing.assert_allclose(d1, p.dq, atol=FD_TOL * max(1, np.abs(p.dq).max()))
    np.testing.assert_allclose(d2, p.ddq, atol=1e-4 * max(1, np.abs(p.ddq).max()))


def test_waypoint_knots_are_joint_space_chord_lengths(rigid):
    pts = np.array([[1.20, 0, 0], [1.22, 0, 0], [1.30, 0, 0]])  # rods move 0.02 then 0.08
    path = path_from_waypoints(pts, rigid)
    np.testing.assert_allclose(path.knots, [0.0, 0.2, 1.0])
    d = joint_displacements(rigid, pts)
    np.testing.assert_allclose(np.diff(d[:, rigid.joint_index("1z")]), [0.02, 0.08])


def test_waypoints_refuse_bad_input(rigid):
    with pytest.raises(ConfigError, match=r"path.points\[1\].*repeats"):
        path_from_waypoints([[1.2, 0, 0], [1.2, 0, 0], [1.3, 0, 0]], rigid)
    with pytest.raises(ConfigError, match="at least 2 points"):
        path_from_waypoints([[1.2, 0, 0]], rigid)
    with pytest.raises(ConfigError, match="finite"):
        path_from_waypoints([[1.2, 0, 0], [np.nan, 0, 0]], rigid)


def test_expression_path_has_exact_derivatives():
    path = path_from_expressions("1.24 + 0.06*sin(20*s)", "s/15", "s*s/30")
    s = np.linspace(0, 1, 11)
    p = path.evaluate(s)
    np.testing.assert_allclose(p.dq[:, 0], 1.2 * np.cos(20 * s), rtol=0, atol=1e-14)
    np.testing.assert_allclose(p.ddq[:, 0], -24 * np.sin(20 * s), rtol=0, atol=1e-13)
    np.testing.assert_allclose(p.ddq[:, 2], 1 / 15, rtol=1e-14)


def test_expression_path_refuses_non_finite_and_bad_names():
    with pytest.raises(ConfigError, match="s = 0"):
        path_from_expressions("log(s)", "0", "0").evaluate(np.linspace(0, 1, 5))
    with pytest.raises(ConfigError, match="path.z"):
        path_from_expressions("t", "0", "0")


def test_path_leaving_a_stroke_is_refused_naming_joint_and_s(rigid):
    lim = Limits.defaults(rigid)
    # d_iz = z - 0.24: z = 1.24 + 0.5 s reaches the 1.30 m rod stroke at s = 0.6.
    path = path_from_expressions("1.24 + 0.5*s", "0", "0")
    with pytest.raises(ConfigError, match=r"joint 1z leaves its stroke .* at s = 0\.60"):
        check_path_strokes(rigid, lim, path)


def test_expression_path_takes_its_coordinates_by_name(rigid):
    """Expressions by coordinate name, in any order; q's columns follow the coordinates."""
    from planner.path import ExpressionPath

    texts = {"beta": "s*s/30", "z": "1.24 + 0.06*s", "alpha": "s/15"}
    path = ExpressionPath(texts, rigid.coordinates)
    same = path_from_expressions("1.24 + 0.06*s", "s/15", "s*s/30", coordinates=rigid.coordinates)
    s = np.linspace(0.0, 1.0, 7)
    np.testing.assert_array_equal(path.evaluate(s).q, same.evaluate(s).q)
    np.testing.assert_allclose(path.evaluate(s).q[:, 2], s * s / 30, rtol=0, atol=1e-15)
    traj = path.evaluate(s).trajectory()
    assert traj.coordinates is rigid.coordinates and path.dimension == 3
    with pytest.raises(ConfigError, match="path: .*for each of the 3 coordinates z alpha beta"):
        ExpressionPath({"z": "1.24", "alpha": "0"}, rigid.coordinates)
    with pytest.raises(ConfigError, match="path: 2 expressions; expected 3, one for each of z"):
        path_from_expressions("1.24", "0")


def test_waypoints_need_one_column_per_coordinate(rigid):
    with pytest.raises(ConfigError, match=r"path.points: shape \(2, 2\); .*\[z, alpha, beta\]"):
        path_from_waypoints([[1.24, 0.0], [1.25, 0.0]], rigid)
    path = path_from_waypoints([[1.24, 0.0, 0.0], [1.25, 0.01, 0.0]], rigid)
    assert path.evaluate(np.array([0.5])).coordinates is rigid.coordinates
