"""Sampling sweeps: reproducible draws, the distributions they claim, resume, bad specs, and
a probability the study estimates against one computed directly."""

from __future__ import annotations

import csv
import json
import logging
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize, stats

from posture_align.errors import ConfigError
from studies.cli import main
from studies.report_uncertainty import exceedances
from studies.sampling import draw, flat_columns, parse_distribution
from studies.sweep import load_study
from tests._helpers import TIMING, run

ROOT = Path(__file__).resolve().parents[2]

STUDY = """
[study]
name = "tol"
[base.trajectory]
kind = "paper"
time = {{ start = 0.0, stop = {stop}, step = {step} }}
[base.mechanism.friction]
model = "none"
{limits}
[[analyses]]
kind = "inverse-dynamics"
allocations = {allocations}
[sweep]
mode = "{mode}"
samples = {samples}
{seed}
"""


def write(
    tmp_path,
    sweep,
    mode="random",
    samples=8,
    seed="seed = 1",
    stop=1.0,
    step=0.5,
    limits="",
    allocations='["mp"]',
    name="study.toml",
):
    path = tmp_path / name
    text = STUDY.format(
        mode=mode,
        samples=samples,
        seed=seed,
        stop=stop,
        step=step,
        limits=limits,
        allocations=allocations,
    )
    path.write_text(text + textwrap.dedent(sweep))
    return path


SWEEP = """
"mechanism.platform.mass" = { normal = [561.0, 20.0] }
"mechanism.platform.com" = { uniform = [[-0.1, -0.05, -0.05], [0.1, 0.05, 0.05]] }
"mechanism.rods.3.A" = [5.5e-3, 2.75e-3]
"""


def read_summary(path):
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(fh)]


# ----------------------------------------------------------------- reproducibility


@pytest.mark.parametrize("mode", ["random", "sobol", "lhs"])
def test_the_draws_depend_only_on_the_seed_and_the_sweep(tmp_path, mode):
    a = load_study(write(tmp_path, SWEEP, mode=mode))
    b = load_study(write(tmp_path, SWEEP, mode=mode, name="again.toml"))
    other = load_study(write(tmp_path, SWEEP, mode=mode, seed="seed = 2", name="other.toml"))
    assert [(c.case_id, c.values) for c in a.cases] == [(c.case_id, c.values) for c in b.cases]
    assert [c.values for c in a.cases] != [c.values for c in other.cases]
    # each grid point (rod area) gets the same 8 draws
    assert len(a.cases) == 16
    first, second = a.cases[:8], a.cases[8:]
    key = ["mechanism.platform.mass", "mechanism.platform.com[0]", "mechanism.platform.com[2]"]
    assert [[c.values[k] for k in key] for c in first] == [
        [c.values[k] for k in key] for c in second
    ]
    assert {c.values["mechanism.rods.3.A"] for c in first} == {5.5e-3}
    assert [c.values["sample"] for c in second] == list(range(8))
    # the draw reaches the case: the values in the summary are the ones set in the case
    c = a.cases[3]
    assert c.data["mechanism"]["platform"]["mass"] == c.values["mechanism.platform.mass"]
    assert c.data["mechanism"]["platform"]["com"] == [
        c.values[f"mechanism.platform.com[{k}]"] for k in range(3)
    ]
    assert a.sampled == [
        "mechanism.platform.mass",
        *[f"mechanism.platform.com[{k}]" for k in range(3)],
    ]


def test_another_process_draws_the_same_cases(tmp_path):
    # no dependence on the interpreter's hash seed or on anything but the file
    path = write(tmp_path, SWEEP, mode="random")
    code = (
        "import json, sys; from pathlib import Path; from studies.sweep import load_study; "
        "s = load_study(Path(sys.argv[1])); "
        "print(json.dumps([[c.case_id, c.values] for c in s.cases]))"
    )
    env = {"PYTHONPATH": str(ROOT), "PYTHONHASHSEED": "12345", "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-c", code, str(path)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    here = [[c.case_id, c.values] for c in load_study(path).cases]
    assert json.loads(out) == json.loads(json.dumps(here))


def test_random_mode_draws_each_input_from_its_own_stream():
    mass = parse_distribution("mechanism.platform.mass", {"normal": [561.0, 20.0]})
    area = parse_distribution("mechanism.rods.3.A", {"uniform": [2e-3, 6e-3]})
    alone = draw("random", 16, [mass], 7)
    both = draw("random", 16, [area, mass], 7)
    longer = draw("random", 32, [mass, area], 7)
    # adding an input, reordering the inputs or drawing more leaves an input's draws alone
    assert (
        [d["mechanism.platform.mass"] for d in alone]
        == [d["mechanism.platform.mass"] for d in both]
        == [d["mechanism.platform.mass"] for d in longer[:16]]
    )


def test_a_killed_sampling_study_resumes_to_the_same_samples(tmp_path, capsys):
    from studies.dataset import read_results
    from studies.ledger import LEDGER

    path = write(tmp_path, SWEEP, mode="lhs", samples=4)
    ref, out = tmp_path / "ref", tmp_path / "out"
    args = ["--workers", "1", "--no-progress", "--batch", "1"]
    assert main(["study", str(path), "--out", str(ref), *args]) == 0
    # a study killed after some cases: the ledger (append-only) holds the first ones
    assert main(["study", str(path), "--out", str(out), *args]) == 0
    lines = (out / LEDGER).read_bytes().splitlines(keepends=True)
    assert len(lines) == 8  # one batch per case
    kept = 5
    (out / LEDGER).write_bytes(b"".join(lines[:kept]))
    (out / "summary.csv").unlink()
    capsys.readouterr()
    assert main(["study", str(path), "--out", str(out), *args]) == 0
    report = capsys.readouterr().out
    assert f"{8 - kept} cases run, {kept} already done" in report
    rows = read_summary(out / "summary.csv")
    assert rows == read_summary(ref / "summary.csv")
    # one row per case and method: nothing counted twice, every sampled value the same
    assert len(rows) == len({r["case"] for r in rows}) == 8
    table = read_results(out, columns=["case"]).to_pydict()["case"]
    assert sorted(table) == sorted(r["case"] for r in rows)
    mass = [float(r["mechanism.platform.mass"]) for r in rows]
    assert mass == [c.values["mechanism.platform.mass"] for c in load_study(path).cases]


# ----------------------------------------------------------------- the distributions

#: Draws for the moment checks; the tolerances are 4 standard errors (a fixed seed: a
#: check that fails says the draws are not what the distribution claims).
N = 4000


@pytest.mark.parametrize("mode", ["random", "sobol", "lhs"])
def test_sample_moments_and_ranges_agree_with_the_distributions(mode):
    specs = {
        "a": {"normal": [561.0, 20.0]},
        "b": {"uniform": [[-0.1, -0.05], [0.1, 0.05]]},
        "c": {"truncnormal": [1.0, 0.5, 0.5, 1.2]},
        "d": {"triangular": [2.0, 3.0, 5.0]},
        "e": {"lognormal": [0.0, 0.25]},
        "f": {"choice": ["x", "y", "z"], "weights": [1.0, 2.0, 1.0]},
    }
    dists = [parse_distribution(k, v) for k, v in specs.items()]
    n = 4096 if mode == "sobol" else N
    out = draw(mode, n, dists, 3)
    col = {k: np.array([d[k] for d in out]) for k in ("a", "c", "d", "e")}
    b = np.array([d["b"] for d in out])
    se = 4 / math.sqrt(n)
    assert abs(col["a"].mean() - 561.0) < 20.0 * se
    assert abs(col["a"].std() / 20.0 - 1) < 1.5 * se  # sd of the sd ≈ σ/√(2n)
    assert b.shape == (n, 2)
    assert np.all((b >= [-0.1, -0.05]) & (b <= [0.1, 0.05]))
    assert stats.kstest(b[:, 0], stats.uniform(-0.1, 0.2).cdf).pvalue > 1e-3
    truncated = stats.truncnorm(-1.0, 0.4, loc=1.0, scale=0.5)
    assert col["c"].min() >= 0.5 and col["c"].max() <= 1.2
    assert stats.kstest(col["c"], truncated.cdf).pvalue > 1e-3
    assert col["d"].min() >= 2.0 and col["d"].max() <= 5.0
    assert abs(col["d"].mean() - 10.0 / 3.0) < col["d"].std() * se
    assert abs(np.median(col["e"]) - 1.0) < 0.25 * 1.3 * se  # median exp(mu)
    counts = [sum(d["f"] == v for d in out) for v in "xyz"]
    assert stats.chisquare(counts, [n / 4, n / 2, n / 4]).pvalue > 1e-3


def test_lhs_puts_one_draw_in_each_stratum_and_sobol_is_balanced():
    u = parse_distribution("u", {"uniform": [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]})
    lhs = np.array([d["u"] for d in draw("lhs", 50, [u], 5)])
    for k in range(3):
        assert sorted(np.floor(lhs[:, k] * 50).astype(int)) == list(range(50))
    sobol = np.array([d["u"] for d in draw("sobol", 64, [u], 5)])
    for k in range(3):  # a base-2 net: 2^m points, each of the 64 intervals holds one
        assert sorted(np.floor(sobol[:, k] * 64).astype(int)) == list(range(64))


def test_sobol_rounds_the_sample_count_up_to_a_power_of_two_and_says_so(tmp_path, caplog):
    with caplog.at_level(logging.WARNING):
        study = load_study(
            write(
                tmp_path,
                '"mechanism.platform.mass" = { normal = [561.0, 20.0] }',
                mode="sobol",
                samples=10,
            )
        )
    assert len(study.cases) == 16
    assert study.sampling is not None and study.sampling.requested == 10
    assert "drawing 16 samples" in caplog.text and "samples = 10" in caplog.text
    assert "drawing 16 samples" in study.sampling.notes[0]


def test_list_values_are_numbers_in_columns():
    assert flat_columns("p.com", [0.1, 0.0, -0.2]) == {
        "p.com[0]": 0.1,
        "p.com[1]": 0.0,
        "p.com[2]": -0.2,
    }
    assert flat_columns("p.I", [[1.0, 0.0], [0.0, 2.0]])["p.I[1][1]"] == 2.0
    assert flat_columns("p.c", ["x", "y"]) == {"p.c": '["x", "y"]'}
    assert flat_columns("p.m", 5.0) == {"p.m": 5.0}


# ----------------------------------------------------------------- bad specs: exit 2

BAD = [
    (  # the median written where mu, its log, belongs: every draw was inf
        '"mechanism.rods.3.E" = { lognormal = [2.05e11, 0.05] }',
        "random",
        "lognormal [mu, sigma] takes mu = log of the median, and its draws reach exp(mu + 10 "
        "sigma) = exp(2.05e+11), beyond the float range, got lognormal = [205000000000.0, "
        "0.05]; for a median of 2.05e+11 give mu = ln(2.05e+11) = 26.0463",
    ),
    (
        '"mechanism.platform.mass" = { normal = [561.0, -20.0] }',
        "random",
        "sweep.mechanism.platform.mass: normal [mean, sd] needs sd > 0, "
        "got normal = [561.0, -20.0]",
    ),
    (
        '"mechanism.platform.mass" = { uniform = [600.0, 500.0] }',
        "random",
        "uniform [low, high] needs low < high, got uniform = [600.0, 500.0]",
    ),
    (
        '"mechanism.platform.com" = { uniform = [[-0.1, 0.0], [0.1, 0.05, 0.05]] }',
        "lhs",
        "lists of finite numbers of one length",
    ),
    (
        '"mechanism.platform.mass" = { gauss = [561.0, 20.0] }',
        "random",
        "expected one distribution (normal, uniform, truncnormal",
    ),
    (  # a near miss of a distribution's name is told the name, whatever its case
        '"mechanism.platform.mass" = { normel = [561.0, 20.0] }',
        "random",
        "got {'normel': [561.0, 20.0]}; did you mean 'normal'?",
    ),
    (
        '"mechanism.platform.mass" = { Uniform = [500.0, 600.0] }',
        "random",
        "got {'Uniform': [500.0, 600.0]}; did you mean 'uniform'?",
    ),
    (  # a vector's relations name the elements that break them
        '"mechanism.platform.com" = { uniform = [[0.1, -0.05, -0.05], [-0.1, 0.05, 0.05]] }',
        "random",
        "sweep.mechanism.platform.com: uniform [low, high] needs low < high (element 0: low "
        "0.1 >= high -0.1), got uniform = [[0.1, -0.05, -0.05], [-0.1, 0.05, 0.05]]",
    ),
    (
        '"mechanism.platform.com" = { truncnormal = [0.0, [0.01, -0.01, 0.01], '
        "[-0.1, -0.1, 0.1], [0.1, 0.1, -0.1]] }",
        "random",
        "truncnormal [mean, sd, low, high] needs sd > 0 and low < high (element 1: sd -0.01 "
        "<= 0; element 2: low 0.1 >= high -0.1)",
    ),
    (
        '"mechanism.platform.com" = { triangular = [[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], '
        "[0.0, 0.1, 0.1]] }",
        "random",
        "needs low < high and low <= mode <= high (element 0: low 0.1 >= high 0; element 1: "
        "mode 0.2 outside [0, 0.1])",
    ),
    ('"mechanism.platform.mass" = { normal = [561.0] }', "random", "normal expects [mean, sd]"),
    (
        '"mechanism.platform.mass" = { triangular = [500.0, 700.0, 600.0] }',
        "random",
        "needs low <= mode <= high",
    ),
    (
        '"mechanism.rods.3.A" = { choice = [1e-3, 2e-3], weights = [1.0] }',
        "random",
        "weights expects 2 numbers >= 0",
    ),
    (
        '"mechanism.platform.mass" = { normal = [561.0, 20.0] }',
        "grid",
        "a distribution needs mode = 'random', 'sobol' or 'lhs' (mode is 'grid')",
    ),
    (
        '"mechanism.platform.mass" = [500.0, 600.0]',
        "sobol",
        "mode 'sobol' draws from distributions, but no path has one",
    ),
]


@pytest.mark.parametrize(("sweep", "mode", "message"), BAD)
def test_a_bad_distribution_exits_2_naming_path_value_and_expectation(
    tmp_path, capsys, sweep, mode, message
):
    path = write(tmp_path, sweep, mode=mode, seed="seed = 1" if mode != "grid" else "")
    if mode == "grid":
        text = path.read_text().replace("samples = 8\n", "")
        path.write_text(text)
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_unequal_zip_lists_are_listed_with_the_file_s_other_problems(tmp_path, capsys):
    path = tmp_path / "zip.toml"
    text = STUDY.format(
        mode="zip", samples=8, seed="", stop=1.0, step=0.5, limits="", allocations='["mp"]'
    ).replace("samples = 8\n", "")
    text = text.replace('name = "tol"', 'name = "tol"\nbogus = 1')
    text += '"mechanism.platform.mass" = [500.0, 600.0]\n"mechanism.rods.3.A" = [5.5e-3]\n'
    path.write_text(text)
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2, lines
    assert "study.bogus: unknown key" in lines[0]
    assert lines[1].endswith(
        "sweep: mode 'zip' needs lists of equal length, got mechanism.platform.mass: 2, "
        "mechanism.rods.3.A: 1"
    )


def test_the_paths_problems_are_listed_with_those_of_the_settings(tmp_path, capsys):
    # samples and seed fail the study file's own check; the paths are checked all the same
    sweep = """
    "mechanism.platform.mass" = { normal = [561.0, -20.0] }
    "mechanism.friction.mu_c" = { choice = [] }
    """
    path = write(tmp_path, sweep, samples=0, seed="seed = -2")
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 4 and "Traceback" not in err, lines
    assert "sweep.samples: input should be greater than or equal to 1, got 0" in lines[0]
    assert "sweep.seed: input should be greater than or equal to 0, got -2" in lines[1]
    assert "sweep.mechanism.platform.mass: normal [mean, sd] needs sd > 0" in lines[2]
    assert "sweep.mechanism.friction.mu_c: choice expects a non-empty list" in lines[3]


def test_samples_and_seed_belong_to_sampling_modes(tmp_path, capsys):
    path = write(tmp_path, '"mechanism.platform.mass" = [500.0, 600.0]', mode="grid")
    assert main(["study", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "sweep.samples: only with mode 'random', 'sobol' or 'lhs' (mode is 'grid')" in err
    assert "sweep.seed: only with mode" in err
    missing = write(tmp_path, SWEEP, name="m.toml")
    missing.write_text(missing.read_text().replace("samples = 8\n", ""))
    with pytest.raises(ConfigError, match="sweep.samples: required for mode 'random'"):
        load_study(missing)
    many = write(tmp_path, SWEEP, samples=6000, name="many.toml")
    with pytest.raises(ConfigError, match=r"12000 cases \(2 grid points × 6000 samples"):
        load_study(many)


def test_a_draw_that_makes_a_case_invalid_names_it(tmp_path, capsys):
    # a normal mass with a huge sd draws negative masses: the case file refuses them
    path = write(tmp_path, '"mechanism.platform.mass" = { normal = [10.0, 100.0] }', samples=16)
    assert main(["study", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "mechanism.platform.mass = -" in err and "greater than 0" in err


@pytest.mark.parametrize(
    ("sweep", "message"),
    [
        (  # unbounded: truncnormal keeps the draws within the field's range
            '"mechanism.platform.mass" = { normal = [100.0, 200.0] }',
            "mechanism.platform.mass: input should be greater than 0; normal(mean=100, sd=200) "
            "draws values <= 0 here: draw it from truncnormal = [mean, sd, low, high] to keep "
            "it within the field's range (> 0)",
        ),
        (  # bounded, its range across the field's bound: narrow it
            '"mechanism.platform.mass" = { uniform = [-300.0, 600.0] }',
            "mechanism.platform.mass: input should be greater than 0; uniform(low=-300, "
            "high=600) draws values <= 0 here (low -300): narrow its range to within the "
            "field's (> 0)",
        ),
        (
            '"mechanism.friction.k_ba" = { uniform = [2.0, 3.0] }',
            "sweep (every case): mechanism.friction.k_ba: input should be less than 1; "
            "uniform(low=2, high=3) draws only values >= 1: its whole range is outside the "
            "field's (> 0 and < 1)",
        ),
    ],
)
def test_a_draw_beyond_its_fields_bound_says_what_to_draw_instead(
    tmp_path, capsys, sweep, message
):
    path = write(tmp_path, sweep, samples=64)
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "Traceback" not in err[0], err


@pytest.mark.parametrize(
    ("sweep", "message"),
    [
        (
            '"mechanism.platform.com" = { uniform = [[-0.1, -0.05], [0.1, 0.05]] }',
            "sweep.mechanism.platform.com: uniform(low=[-0.1, -0.05], high=[0.1, 0.05]) draws "
            "lists of 2 numbers; mechanism.platform.com expects exactly 3 elements",
        ),
        (
            '"mechanism.platform.com" = { uniform = [[0, 0, 0, 0], [1, 1, 1, 1]] }',
            "draws lists of 4 numbers; mechanism.platform.com expects exactly 3 elements",
        ),
        (
            '"plan.grid" = { uniform = [50, 150] }',
            "sweep.plan.grid: uniform(low=50, high=150) draws real numbers; plan.grid takes "
            "whole numbers: draw them with choice",
        ),
        (  # a field of given words: choice of them
            '"trajectory.kind" = { normal = [0.0, 1.0] }',
            "sweep.trajectory.kind: normal(mean=0, sd=1) draws real numbers; trajectory.kind "
            "takes one of the words 'paper', 'expression', 'csv': draw it with choice (e.g. "
            '{ choice = ["paper", "expression", "csv"] })',
        ),
        (
            '"mechanism.preset" = { uniform = [0.0, 1.0] }',
            "sweep.mechanism.preset: uniform(low=0, high=1) draws real numbers; "
            "mechanism.preset takes a name (wang2023, 3ppps, 4ppps): draw it with choice",
        ),
    ],
)
def test_a_draw_its_field_cannot_take_is_said_once(tmp_path, capsys, sweep, message):
    path = write(tmp_path, sweep, samples=10)
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_a_problem_of_every_draw_is_one_line_without_the_drawn_values(tmp_path, capsys):
    path = write(tmp_path, '"mechanism.platform.mass" = { normal = [-100.0, 1.0] }', samples=10)
    assert main(["study", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sweep (every case): mechanism.platform.mass: " in err[0], err


def test_the_case_count_is_said_before_the_cases_are_checked(tmp_path, capsys):
    path = write(tmp_path, SWEEP, samples=600)
    calls = []
    study = load_study(path, lambda name, checked, cases: calls.append((name, checked, cases)))
    assert calls == [
        ("tol", 0, 1200),
        ("tol", 500, 1200),
        ("tol", 1000, 1200),
        ("tol", 1200, 1200),
    ]
    assert len(study.cases) == 1200
    bad = write(tmp_path, '"mechanism.platform.mass" = { normal = [-100.0, 1.0] }', name="b.toml")
    assert main(["study", str(bad), "--out", str(tmp_path / "o")]) == 2
    out = capsys.readouterr().out
    assert out == "study tol: expanding and checking 8 cases …\n"


# ----------------------------------------------------------------- a known probability


def test_the_estimated_probability_covers_the_exact_one(tmp_path):
    """P(2z exceeds its upper bound) for a normal platform mass, found directly.

    Friction off and Moore–Penrose allocation: the 2z drive grows with the
    mass. The bound is set at the peak 2z drive of a 575 kg platform; the
    mass at which the peak reaches it is then found by root-finding on
    single inverse-dynamics runs (the library, not the study runner), and the
    exact probability is 1 − Φ((m* − 561) / 20).
    """
    from studies.case import build_case
    from studies.config import validate_case
    from studies.entry import with_method
    from studies.run import run_inverse_dynamics

    base = {
        "trajectory": {"kind": "paper", "time": {"start": 0.0, "stop": 20.0, "step": 0.5}},
        "mechanism": {"friction": {"model": "none"}},
    }

    def peak_2z(mass: float) -> float:
        data = json.loads(json.dumps(base))
        data["mechanism"]["platform"] = {"mass": mass}
        case = with_method(build_case(validate_case(data)), "mp")
        result = run_inverse_dynamics(case)
        k = result.problem.actuator_names.index("2z")
        return float(np.max(result.drive[:, k]))

    bound = peak_2z(575.0)
    threshold = optimize.brentq(lambda m: peak_2z(m) - bound, 500.0, 650.0, xtol=1e-9)
    assert peak_2z(threshold - 1.0) < bound < peak_2z(threshold + 1.0)  # it rises with mass
    exact = float(stats.norm.sf(threshold, loc=561.0, scale=20.0))
    assert 0.2 < exact < 0.3

    limits = f"[base.limits.drive]\n2z = [-4000.0, {bound!r}]"
    path = write(
        tmp_path,
        '"mechanism.platform.mass" = { normal = [561.0, 20.0] }',
        samples=200,
        stop=20.0,
        step=0.5,
        limits=limits,
    )
    study = load_study(path)
    from studies.entry import run_study

    outcome = run_study(study, tmp_path / "o", workers=2)
    found = {
        e.limit: e
        for e in exceedances(outcome.rows, [], {c.case_id: c.limits for c in study.cases})
    }
    drive = found["drive bounds (any actuator)"]
    assert drive.cases == 200
    assert drive.low <= exact <= drive.high
    # each case's verdict agrees with the direct threshold (the draws straddle it)
    beyond = {r["case"] for r in outcome.rows if r["status"] != "ok"}
    for c in study.cases:
        m = c.values["mechanism.platform.mass"]
        if abs(m - threshold) > 1e-6:
            assert (c.case_id in beyond) == (m > threshold)
    html = (tmp_path / "o" / "report.html").read_text()
    assert "Probability of exceeding each limit" in html and "Clopper" in html
    # the headline: mp broke the 2z bound in some cases, so it is not said to hold them
    k = len(beyond)
    assert 0 < k < 200
    assert f"Fewest beyond a limit: mp, {k} of 200" in html


def test_the_one_length_of_a_list_field_is_read_from_the_case_models():
    from studies.sweep_checks import fixed_length

    assert fixed_length("mechanism.platform.com") == 3  # Vec3 | None
    assert fixed_length("mechanism.positioners[0].anchor") == 3
    assert fixed_length("mechanism.positioners") is None  # at least one, no most
    assert fixed_length("mechanism.coordinates") is None  # 1 to 6
    assert fixed_length("limits.drive.2z") == 2  # an entry of a table keyed by name: a pair
    assert fixed_length("limits.drive") is None  # the table itself
    assert fixed_length("limits.velocity.2z") is None  # a number, not a list
    assert fixed_length("no.such.field") is None


def test_a_sampling_table_without_a_mode_says_which_mode_to_write(tmp_path, capsys):
    # the default mode lists values: a distribution, samples or seed under it says what to write
    path = tmp_path / "s.toml"
    path.write_text(
        '[study]\nname = "s"\n[[analyses]]\nkind = "inverse-dynamics"\n[sweep]\nsamples = 8\n'
        '"mechanism.platform.mass" = { normal = [561.0, 20.0] }\n'
    )
    code, _, err = run(capsys, "study", path, "--out", tmp_path / "o")
    assert code == 2 and "Traceback" not in err
    assert "sweep.mode: 'grid' lists the values of each path; to draw samples from " \
        'distributions, write mode = "random", "sobol" or "lhs" in [sweep]' in err


@pytest.mark.parametrize(
    ("mode", "hint"), [("LHS", "did you mean 'lhs'?"), ("sobel", "did you mean 'sobol'?")]
)
def test_a_mode_in_the_wrong_case_or_misspelt_is_named(tmp_path, capsys, mode, hint):
    path = tmp_path / "s.toml"
    path.write_text(f'[study]\nname = "s"\n[sweep]\nmode = "{mode}"\nsamples = 8\n')
    code, _, err = run(capsys, "study", path, "--out", tmp_path / "o")
    assert code == 2 and "sweep.mode: input should be" in err and hint in err


def test_too_many_sobol_samples_are_told_the_power_of_2_that_fits(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(
        '[study]\nname = "s"\n[[analyses]]\nkind = "inverse-dynamics"\n[sweep]\n'
        'mode = "sobol"\nsamples = 9000\n"mechanism.platform.mass" = { normal = [561.0, 20.0] }\n'
    )
    code, _, err = run(capsys, "study", path, "--out", tmp_path / "o")
    assert code == 2
    assert "or draw at most samples = 8192 (a power of 2, as mode 'sobol' needs)" in err
