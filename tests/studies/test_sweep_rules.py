"""Rules between a sweep's paths, its settings and the analyses, checked before anything runs.

Each study here is refused at load (exit 2) with one line naming what is
wrong, and writes nothing.
"""

import textwrap

import pytest

from studies.cli import main
from studies.sweep import SweepConfig, load_study
from studies.sweep_paths import SWEEP_SETTINGS

HEAD = """
[study]
name = "rules"
[base.trajectory]
kind = "paper"
time = { start = 0.0, stop = 0.5, step = 0.05 }
"""
#: The same on the 3ppps preset, whose rods are named A, B, C (A is also a rod field).
HEAD_3PPPS = HEAD.replace(
    "[base.trajectory]", '[base.mechanism]\npreset = "3ppps"\n[base.trajectory]'
)
ID_DC_MP = '[[analyses]]\nkind = "inverse-dynamics"\nallocations = ["dc", "mp"]\n'


def refused(tmp_path, capsys, text):
    """Run the study; assert exit 2 and nothing written; return the error lines."""
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(text))
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--no-progress"]) == 2
    assert not out.exists()
    err = capsys.readouterr().err
    return [line.partition(f"{path}: ")[2] for line in err.splitlines() if f"{path}: " in line]


OVERLAPS = [
    (  # grid: a table and a key inside it
        "grid",
        '"mechanism.rods.3" = [{ A = 2.75e-3 }]\n"mechanism.rods.3.E" = [1.0e11, 2.05e11]\n',
        "mechanism.rods.3.E",
        "mechanism.rods.3",
    ),
    (  # zip: the same, element-wise
        "zip",
        '"mechanism.rods.3" = [{ A = 2.75e-3 }, { A = 5.5e-3 }]\n'
        '"mechanism.rods.3.E" = [1.0e11, 2.05e11]\n',
        "mechanism.rods.3.E",
        "mechanism.rods.3",
    ),
    (  # sampled both
        "lhs",
        'samples = 4\n"mechanism.friction" = { choice = [{ model = "coulomb" }] }\n'
        '"mechanism.friction.mu_c" = { uniform = [0.005, 0.05] }\n',
        "mechanism.friction.mu_c",
        "mechanism.friction",
    ),
    (  # the inner key written first
        "random",
        'samples = 4\n"mechanism.platform.mass" = { uniform = [400.0, 600.0] }\n'
        '"mechanism.platform" = { choice = [{ mass = 500.0 }, { mass = 561.0 }] }\n',
        "mechanism.platform.mass",
        "mechanism.platform",
    ),
    (  # a grid table and a sampled key inside it
        "sobol",
        'samples = 4\n"mechanism.platform" = [{ mass = 500.0 }, { mass = 561.0 }]\n'
        '"mechanism.platform.mass" = { uniform = [400.0, 600.0] }\n',
        "mechanism.platform.mass",
        "mechanism.platform",
    ),
]


@pytest.mark.parametrize(("mode", "sweep", "inner", "outer"), OVERLAPS)
def test_a_path_inside_another_swept_path_is_refused(tmp_path, capsys, mode, sweep, inner, outer):
    lines = refused(tmp_path, capsys, HEAD + ID_DC_MP + f'[sweep]\nmode = "{mode}"\n' + sweep)
    assert lines == [
        f"sweep.{inner}: inside sweep.{outer}, which is swept too (each case would set one "
        f"over the other, and the summary would record values that did not run): sweep "
        f"{inner} alone, or put {inner.rpartition('.')[2]} inside the values of {outer}"
    ]


def test_two_spellings_of_one_rod_field_are_refused(tmp_path, capsys):
    # [mechanism.rods.3] is read as mechanism.rods.per_rod.3: both names set one field
    lines = refused(
        tmp_path,
        capsys,
        HEAD + ID_DC_MP + '[sweep]\n"mechanism.rods.3.A" = [5.5e-3, 2.75e-3]\n'
        '"mechanism.rods.per_rod.3.A" = [1e-3]\n',
    )
    assert lines == [
        "sweep.mechanism.rods.per_rod.3.A: the same field as sweep.mechanism.rods.3.A: "
        "sweep it once"
    ]


def test_a_rod_named_as_a_rod_field_has_one_spelling_too(tmp_path, capsys):
    # 3ppps's rods are A, B, C: mechanism.rods.A.E is rod A's E, as is per_rod.A.E
    lines = refused(
        tmp_path,
        capsys,
        HEAD_3PPPS
        + ID_DC_MP
        + '[sweep]\n"mechanism.rods.A.E" = [1e11]\n"mechanism.rods.per_rod.A.E" = [2e11]\n',
    )
    assert lines == [
        "sweep.mechanism.rods.per_rod.A.E: the same field as sweep.mechanism.rods.A.E: "
        "sweep it once"
    ]


def test_a_rod_named_as_a_rod_field_swept_whole_is_its_table(tmp_path, capsys):
    # 3ppps: "mechanism.rods.A" with table values is rod A's table, so rods.A.E is inside it
    lines = refused(
        tmp_path,
        capsys,
        HEAD_3PPPS
        + ID_DC_MP
        + '[sweep]\n"mechanism.rods.A" = [{ E = 1.0e11 }]\n"mechanism.rods.A.E" = [1e11, 2e11]\n',
    )
    assert len(lines) == 1 and lines[0].startswith(
        "sweep.mechanism.rods.A.E: inside sweep.mechanism.rods.A, which is swept too"
    ), lines


def test_two_keys_of_one_rod_in_two_spellings_both_run(tmp_path):
    """rods.3.A and rods.per_rod.3.E are two fields of rod 3: each case's validated rod
    holds both swept values (one spelling's table replaced the other's before)."""
    path = tmp_path / "s.toml"
    path.write_text(
        HEAD + ID_DC_MP + '[sweep]\n"mechanism.rods.3.A" = [2.75e-3]\n'
        '"mechanism.rods.per_rod.3.E" = [1.0e11, 2.05e11]\n'
    )
    from studies.config import validate_case

    rods = [validate_case(c.data).mechanism.rods.per_rod["3"] for c in load_study(path).cases]
    assert [(r.A, r.E) for r in rods] == [(2.75e-3, 1.0e11), (2.75e-3, 2.05e11)]


def test_a_choice_value_is_not_blamed_for_the_case_s_own_problem(tmp_path, capsys):
    # the grid's mass of -1 is the cases' problem, said once as theirs, not per choice value
    lines = refused(
        tmp_path,
        capsys,
        HEAD + ID_DC_MP + '[sweep]\nmode = "random"\nsamples = 2\n'
        '"mechanism.platform.mass" = [-1.0, 561.0]\n'
        '"mechanism.friction.model" = { choice = ["none", "coulomb"] }\n',
    )
    assert lines and not any("choice[" in line for line in lines), lines
    assert any("mechanism.platform.mass: input should be greater than 0" in ln for ln in lines)


def test_a_sweep_problem_is_said_before_the_cases_are_expanded(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(
        HEAD + ID_DC_MP + '[sweep]\n"mechanism.rods.3" = [{ A = 2.75e-3 }]\n'
        '"mechanism.rods.3.E" = [1.0e11, 2.05e11]\n'
    )
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out)]) == 2
    assert "expanding and checking" not in capsys.readouterr().out


def test_disjoint_paths_and_siblings_still_load(tmp_path):
    # a rod default and a rod's override, and two keys of one table, do not overlap
    path = tmp_path / "s.toml"
    path.write_text(
        HEAD + ID_DC_MP + '[sweep]\n"mechanism.rods.E" = [2.05e11]\n'
        '"mechanism.rods.3" = [{ A = 2.75e-3 }]\n"mechanism.platform.mass" = [500.0]\n'
        '"mechanism.platform.com" = [[0.0, 0.0, 0.0]]\n'
    )
    assert len(load_study(path).cases) == 1


def test_a_swept_table_is_not_shared_between_cases(tmp_path):
    # every case holds its own copy of a swept table: changing one changes no other
    path = tmp_path / "s.toml"
    path.write_text(
        HEAD + ID_DC_MP + '[sweep]\n"mechanism.rods.3" = [{ A = 2.75e-3 }]\n'
        '"mechanism.platform.mass" = [500.0, 561.0]\n'
    )
    a, b = load_study(path).cases
    assert a.data["mechanism"]["rods"]["3"] is not b.data["mechanism"]["rods"]["3"]


def test_a_swept_allocation_method_no_analysis_runs_is_refused(tmp_path, capsys):
    compare = '[[analyses]]\nkind = "compare"\n'
    lines = refused(
        tmp_path,
        capsys,
        HEAD + ID_DC_MP + compare + '[sweep]\n"allocation.method" = ["dc", "qp"]\n',
    )
    assert lines == [
        "sweep.allocation.method: no analysis runs it (analyses[0] (inverse-dynamics) runs "
        "its allocations dc, mp; analyses[1] (compare) runs dc, mp, qp, minmax, polygon, its "
        "default), so each row would record a method it did not run: sweep the methods in "
        "an analysis's allocations, or leave allocations out of an inverse-dynamics "
        "analysis to run [allocation] method"
    ]


def test_a_swept_allocation_method_is_refused_when_drawn_too(tmp_path, capsys):
    sweep = (
        '[sweep]\nmode = "random"\nsamples = 2\n'
        '"allocation.method" = { choice = ["dc", "qp"] }\n'
        '"mechanism.platform.mass" = { uniform = [500.0, 600.0] }\n'
    )
    [line] = refused(tmp_path, capsys, HEAD + ID_DC_MP + sweep)
    assert line.startswith("sweep.allocation.method: no analysis runs it (analyses[0] ")


@pytest.mark.parametrize(
    "swept",
    [
        '"allocation" = [{ method = "qp" }, { method = "dc" }]\n',
        'mode = "random"\nsamples = 2\n"allocation" = { choice = [{ method = "qp" }] }\n',
    ],
)
def test_a_method_inside_a_table_swept_whole_is_refused_too(tmp_path, capsys, swept):
    [line] = refused(tmp_path, capsys, HEAD + ID_DC_MP + "[sweep]\n" + swept)
    assert line.startswith(
        "sweep.allocation (its method): no analysis runs it (analyses[0] (inverse-dynamics) "
        "runs its allocations dc, mp)"
    )
    # read by an analysis without allocations, the same sweep runs
    path = tmp_path / "ok.toml"
    path.write_text(HEAD + '[[analyses]]\nkind = "inverse-dynamics"\n[sweep]\n' + swept)
    assert {c.data["allocation"]["method"] for c in load_study(path).cases} <= {"qp", "dc"}


def test_a_swept_allocation_method_one_analysis_runs_loads(tmp_path):
    # the second analysis runs [allocation] method: the sweep is meaningful for its rows
    path = tmp_path / "s.toml"
    path.write_text(
        HEAD + ID_DC_MP + '[[analyses]]\nkind = "inverse-dynamics"\n'
        '[sweep]\n"allocation.method" = ["dc", "qp"]\n'
    )
    study = load_study(path)
    assert [c.data["allocation"]["method"] for c in study.cases] == ["dc", "qp"]


def test_a_swept_plan_allocation_every_plan_analysis_overrides_is_refused(tmp_path, capsys):
    plan = '[[analyses]]\nkind = "plan"\nmethod = "toppra"\nallocations = ["dc", "free"]\n'
    sweep = '[sweep]\n"plan.allocation" = ["mp"]\n"plan.method" = ["ocp"]\n'
    lines = refused(tmp_path, capsys, HEAD + plan + sweep)  # (the base has no [path] either)
    assert (
        "sweep.plan.allocation: no analysis runs it (analyses[0] (plan) runs its allocations "
        "dc, free), so each row would record a method it did not run: sweep the methods in "
        "an analysis's allocations, or leave allocations out of a plan analysis to run "
        "[plan] allocation"
    ) in lines
    assert (
        "sweep.plan.method: no analysis runs it (analyses[0] (plan) runs its method toppra), "
        "so each row would record a method it did not run: write one plan analysis per "
        "planner instead"
    ) in lines


def test_a_choice_value_no_draw_picks_is_validated_too(tmp_path, capsys):
    # weight 0: "600" is never drawn, yet a case file refuses mass = "600"
    sweep = (
        '[sweep]\nmode = "random"\nsamples = 4\n'
        '"mechanism.platform.mass" = { choice = [500.0, "600"], weights = [1, 0] }\n'
    )
    lines = refused(tmp_path, capsys, HEAD + ID_DC_MP + sweep)
    assert lines == [
        "sweep.mechanism.platform.mass: choice[1]: mechanism.platform.mass: input should be "
        "a valid number, got '600'"
    ]


def test_a_choice_of_tables_names_the_field_inside(tmp_path, capsys):
    sweep = (
        '[sweep]\nmode = "lhs"\nsamples = 2\n"mechanism.friction" = { choice = '
        '[{ model = "coulomb" }, { model = "coulomb", mu_c = -1.0 }], weights = [1, 0] }\n'
    )
    [line] = refused(tmp_path, capsys, HEAD + ID_DC_MP + sweep)
    assert line.startswith("sweep.mechanism.friction: choice[1]: mechanism.friction.mu_c: ")
    assert line.endswith("got -1.0")


def test_the_settings_are_those_of_the_sweep_table():
    assert set(SWEEP_SETTINGS) == set(SweepConfig.model_fields)


@pytest.mark.parametrize(
    ("mode", "typo", "setting"),
    [
        ("lhs", "sed = 3", "seed"),
        ("lhs", "sample = 8", "samples"),
        ("grid", "mod = 'zip'", "mode"),
    ],
)
def test_a_misspelt_setting_gets_a_suggestion(tmp_path, capsys, mode, typo, setting):
    samples = "" if "sample" in typo or mode == "grid" else "samples = 4\n"
    sweep = f'[sweep]\nmode = "{mode}"\n{samples}{typo}\n' + (
        '"mechanism.platform.mass" = { uniform = [500.0, 600.0] }\n' if mode != "grid" else ""
    )
    lines = refused(tmp_path, capsys, HEAD + ID_DC_MP + sweep)
    assert lines == [
        f"sweep.{typo.split()[0]}: unknown key; did you mean {setting!r}? (the settings of "
        "[sweep]: mode, samples, seed; any other key is a dotted case-file path)"
    ]


def test_a_whole_top_level_table_is_still_a_path(tmp_path):
    # "plan" is close to no setting, "trajectory" is a case table: both are swept paths
    path = tmp_path / "s.toml"
    path.write_text(
        HEAD + ID_DC_MP + '[sweep]\n"trajectory" = [{ kind = "paper", time = '
        "{ start = 0.0, stop = 0.5, step = 0.05 } }]\n"
    )
    assert load_study(path).paths == ["trajectory"]


def test_a_study_without_analyses_says_so_without_echoing_the_file(tmp_path, capsys):
    lines = refused(tmp_path, capsys, HEAD + '[sweep]\n"mechanism.platform.mass" = [500.0]\n')
    assert lines == [
        "analyses: missing: a study needs at least one [[analyses]] table, e.g. "
        '[[analyses]] kind = "inverse-dynamics" allocations = ["dc", "mp"] (docs/study.md)'
    ]


def test_counts_of_one_are_singular(tmp_path, capsys):
    from studies.wording import count, samples_exceed_limits

    assert samples_exceed_limits(1).startswith("1 sample exceeds the [limits]")
    assert samples_exceed_limits(2).startswith("2 samples exceed the [limits]")
    assert (count(1, "case"), count(2, "case"), count(0, "case")) == (
        "1 case",
        "2 cases",
        "0 cases",
    )
    assert count(1, "analysis", "analyses") == "1 analysis"
    # one case of two shares a problem with one other: "and 1 other case"
    sweep = (
        '[sweep]\n"mechanism.platform.mass" = [-1.0, 561.0]\n'
        '"mechanism.rods.3.A" = [5.5e-3, 2.75e-3]\n'
    )
    [line] = refused(tmp_path, capsys, HEAD + ID_DC_MP + sweep)
    assert " and 1 other case)" in line


def test_an_allocation_method_no_draw_picks_is_checked_too(tmp_path, capsys):
    lines = refused(
        tmp_path,
        capsys,
        HEAD + '[[analyses]]\nkind = "inverse-dynamics"\n[sweep]\nmode = "random"\nsamples = 2\n'
        '"allocation.method" = { choice = ["dc", "bogus"], weights = [1, 0] }\n',
    )
    assert any(
        line.startswith(
            "sweep.allocation.method: choice[1]: allocation.method: unknown method 'bogus'"
        )
        for line in lines
    ), lines


def test_a_base_without_the_motion_an_analysis_runs_on_is_refused_at_load(tmp_path, capsys):
    """A 3ppps base with no [trajectory]: an inverse dynamics has no motion to run on; said
    once before any case runs, not as a failed row of each."""
    head = '[study]\nname = "b"\n[base]\nmechanism = { preset = "3ppps" }\n'
    sweep = '[sweep]\n"mechanism.platform.mass" = [400.0, 420.0, 440.0]\n'
    [line] = refused(tmp_path, capsys, head + '[[analyses]]\nkind = "inverse-dynamics"\n' + sweep)
    assert line.startswith(
        "sweep (every case): analyses[0] (inverse-dynamics): trajectory: required here; this "
        "machine's coordinates are x y z alpha beta gamma"
    )
