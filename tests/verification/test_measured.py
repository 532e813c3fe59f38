"""Reading measured drive logs: columns, units, and every mistake named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dynamics.mechanism import without_friction
from dynamics.newton_euler import inverse_dynamics
from dynamics.presets import wang2023
from dynamics.trajectory import paper_trajectory
from posture_align.errors import ConfigError
from studies.output import write_forces_csv
from tests._helpers import (
    ACTUATORS,
    good_rows,
    log_times,
    noisy,
    small_log,
    truth,
    write_log,
)
from verification.align import compare_measured
from verification.denoise import DenoiseOptions
from verification.measured import MeasuredLog, read_log


def test_read_log_matches_columns_in_any_case_and_ignores_comments(tmp_path: Path) -> None:
    t = log_times()[:50]
    drive = truth(t)
    path = write_log(tmp_path / "log.csv", t, drive, ["1Z", "2x", "drive_2z", "3z"])
    log = read_log(path, ACTUATORS)
    assert log.actuators == ACTUATORS and log.unit == "N" and log.path == str(path)
    np.testing.assert_array_equal(log.t, t)
    np.testing.assert_array_equal(log.drive, drive)
    assert not log.drive.flags.writeable


def test_read_log_columns_mapping(tmp_path: Path) -> None:
    path = small_log(tmp_path / "log.csv", good_rows(), header="time,F_a,F_b")
    log = read_log(path, ["1z", "2x"], time_column="Time", columns={"1z": "f_a", "2x": "F_B"})
    np.testing.assert_array_equal(log.drive[:, 1], 5.0 + np.arange(10))


def test_forces_csv_reads_back_and_matches_the_model_exactly(tmp_path: Path) -> None:
    result = inverse_dynamics(without_friction(wang2023()), paper_trajectory(), "dc")
    write_forces_csv(tmp_path / "forces.csv", result)
    names = result.problem.actuator_names
    log = read_log(tmp_path / "forces.csv", names)
    np.testing.assert_array_equal(log.drive, result.drive)
    comparison = compare_measured(log, result.t, result.drive, denoise=DenoiseOptions())
    # A noise-free log of the model itself: the lag is 0 and the denoising
    # leaves a smooth signal alone (σ estimated from its finest details ~ 0).
    assert abs(comparison.lag) < 1e-9
    assert np.all(comparison.max_deviation < 1e-6)


def test_a_3ppps_forces_csv_reads_back_by_its_actuator_names(tmp_path: Path) -> None:
    # nine drives Ax … Cz beside the six pose columns x … gamma and the joint forces FAx …
    import posture_align as pa

    case = pa.load_case(Path(__file__).resolve().parents[2] / "studies/examples/3ppps.toml")
    result = pa.inverse_dynamics(case)
    write_forces_csv(tmp_path / "forces.csv", result)
    names = result.problem.actuator_names
    assert len(names) == 9
    log = read_log(tmp_path / "forces.csv", names)
    np.testing.assert_array_equal(log.drive, result.drive)


def test_current_log_with_force_constants_equals_the_force_log(tmp_path: Path) -> None:
    t = log_times()[:200]
    drive = noisy(t)
    constants = {"1z": 85.0, "2x": 12.5, "2z": 90.0, "3z": 77.7}
    amps = drive / np.array([constants[a] for a in ACTUATORS])
    forces = read_log(write_log(tmp_path / "n.csv", t, drive, list(ACTUATORS)), ACTUATORS)
    currents = read_log(
        write_log(tmp_path / "a.csv", t, amps, list(ACTUATORS)),
        ACTUATORS,
        unit="A",
        force_constant={**constants, "4z": 80.0},
    )
    assert currents.unit == "A"
    np.testing.assert_allclose(currents.drive, forces.drive, rtol=1e-14)


def test_missing_columns_are_all_named_with_the_file_columns(tmp_path: Path) -> None:
    path = small_log(tmp_path / "log.csv", good_rows())
    with pytest.raises(ConfigError) as info:
        read_log(path, ["1z", "2z", "4z"])
    message = str(info.value)
    assert "2z ('2z' or 'drive_2z')" in message and "4z ('4z' or 'drive_4z')" in message
    assert "the file has columns t, 1z, 2x" in message and "verify.measured.columns" in message


def test_missing_time_column(tmp_path: Path) -> None:
    path = small_log(tmp_path / "log.csv", good_rows())
    with pytest.raises(ConfigError, match=r"verify\.measured\.time_column \('time'\)") as err:
        read_log(path, ["1z"], time_column="time")
    # the hint is the key that names the time column, not the actuators' mapping
    assert str(err.value).endswith("or set verify.measured.time_column to the time column's name")


def test_non_monotonic_time_names_the_line_and_both_times(tmp_path: Path) -> None:
    rows = good_rows()
    rows[6] = "0.5,1700,5"  # after t = 0.5 on the row before: line 8 of the file
    path = small_log(tmp_path / "log.csv", rows)
    with pytest.raises(ConfigError) as info:
        read_log(path, ["1z", "2x"])
    message = str(info.value)
    assert "line 8: t = 0.5 s is not after 0.5 s on line 7" in message
    assert "strictly increasing" in message


def test_non_numeric_and_non_finite_values_name_line_and_column(tmp_path: Path) -> None:
    rows = good_rows()
    rows[3] = "0.3,1703,n/a"
    with pytest.raises(ConfigError, match=r"line 5: 2x = 'n/a'; expected a number"):
        read_log(small_log(tmp_path / "a.csv", rows), ["1z", "2x"])
    rows[3] = "0.3,inf,5"
    with pytest.raises(ConfigError, match=r"line 5: 1z = 'inf'; expected a finite"):
        read_log(small_log(tmp_path / "b.csv", rows), ["1z", "2x"])


def test_short_missing_and_misconfigured_logs(tmp_path: Path) -> None:
    path = small_log(tmp_path / "log.csv", good_rows(7))
    with pytest.raises(ConfigError, match="has 7 data rows; expected at least 8"):
        read_log(path, ["1z"])
    with pytest.raises(ConfigError, match="does not exist"):
        read_log(tmp_path / "nope.csv", ["1z"])
    with pytest.raises(ConfigError, match=r"verify\.measured\.unit = 'mA'"):
        read_log(path, ["1z"], unit="mA")
    with pytest.raises(ConfigError, match=r"verify\.measured\.columns\.3z: .* one of 1z"):
        read_log(path, ["1z"], columns={"3z": "x"})


def test_missing_or_bad_force_constant(tmp_path: Path) -> None:
    path = small_log(tmp_path / "log.csv", good_rows())
    with pytest.raises(ConfigError, match=r"verify\.measured\.force_constant\.2x is missing"):
        read_log(path, ["1z", "2x"], unit="A", force_constant={"1z": 80.0})
    with pytest.raises(ConfigError, match=r"force_constant\.2x = -3\.0; expected a finite"):
        read_log(path, ["1z", "2x"], unit="A", force_constant={"1z": 80.0, "2x": -3.0})


def test_two_actuators_on_one_column_are_refused(tmp_path: Path) -> None:
    path = small_log(tmp_path / "a.csv", good_rows())
    with pytest.raises(ConfigError, match="1z and 2x would both read column '1z'"):
        read_log(path, ["1z", "2x"], columns={"2x": "1z"})


def test_a_row_with_a_cell_more_than_the_header_is_refused_naming_its_line(
    tmp_path: Path,
) -> None:
    rows = good_rows()
    rows[4] = "0.4,1704,5,9"  # a value with no column: which is 2x's is a guess
    path = small_log(tmp_path / "a.csv", rows)
    with pytest.raises(ConfigError, match=r"line 6 has 4 cells and the header 3 \(t, 1z, 2x\)"):
        read_log(path, ["1z", "2x"])
    rows[4] = "0.4,1704,9,"  # a trailing delimiter, nothing in it: read
    log = read_log(small_log(tmp_path / "b.csv", rows), ["1z", "2x"])
    assert log.drive[4, 1] == 9.0


def test_a_drive_two_columns_could_hold_is_refused_unless_columns_picks_one(
    tmp_path: Path,
) -> None:
    rows = [f"{0.1 * i!r},{1700.0 + i},{1800.0 + i},{5.0 + i}" for i in range(10)]
    path = small_log(tmp_path / "a.csv", rows, header="t,1z,drive_1z,2x")
    with pytest.raises(ConfigError, match=r"columns '1z' and 'drive_1z' could each be 1z's "
                       r"drive; .*set verify\.measured\.columns\.1z"):
        read_log(path, ["1z", "2x"])
    log = read_log(path, ["1z", "2x"], columns={"1z": "drive_1z"})
    assert log.drive[0, 0] == 1800.0


def test_a_semicolon_log_and_a_units_row_say_what_they_look_like(tmp_path: Path) -> None:
    rows = good_rows()
    semi = small_log(tmp_path / "semi.csv", [r.replace(",", ";") for r in rows],
                     header="t;1z;2x")
    with pytest.raises(ConfigError, match=r"write the file with commas \(its header is "
                       r"separated by ';'\)$"):
        read_log(semi, ["1z", "2x"])
    units = small_log(tmp_path / "units.csv", ["s,N,N", *rows])
    with pytest.raises(ConfigError, match=r"line 2: t = 's'; expected a number \(a units row "
                       r"under the header\? make it a comment: start it with #\)"):
        read_log(units, ["1z", "2x"])
    later = small_log(tmp_path / "later.csv", [*rows[:3], "x,1,2", *rows[3:]])
    with pytest.raises(ConfigError, match=r"line 5: t = 'x'; expected a number$"):
        read_log(later, ["1z", "2x"])  # a text cell further down is just that


def test_a_log_that_covers_part_of_the_model_says_which_part() -> None:
    t = log_times()[:5001]  # 0 to 5 s of the model's 20
    model_t = np.linspace(0.0, 20.0, 2001)
    log_ = compare_measured(MeasuredLog(t, truth(t), ACTUATORS, "part", "N"), model_t,
                            truth(model_t), denoise=DenoiseOptions(), time_offset=0.0)
    assert any(n.startswith("the log covers 0 to 5 s of the model's 0 to 20 s (25 %)")
               for n in log_.notes), log_.notes
