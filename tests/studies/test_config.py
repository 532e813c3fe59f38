"""Reading case and study files: hostile files give one clear ConfigError, never a traceback."""

import time

import pytest

from posture_align.errors import ConfigError
from studies.config import (
    MAX_DEPTH,
    MAX_ECHO,
    MAX_ERRORS,
    MAX_PLAN_NODES,
    check_safe_name,
    load_case,
    read_mapping,
    validate_case,
)

LAUGHS = "\n".join(
    [
        'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]',
        *(
            f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]"
            for p, c in zip("abcdefgh", "bcdefghi", strict=True)
        ),
    ]
)


def test_yaml_aliases_are_refused_at_once(tmp_path):
    path = tmp_path / "laughs.yaml"
    path.write_text(LAUGHS)
    assert len(LAUGHS) < 600  # expands to 9**9 strings if aliases were followed
    start = time.perf_counter()
    with pytest.raises(ConfigError, match=r"laughs.yaml: line 2: YAML aliases \(\*a\)"):
        read_mapping(path)
    assert time.perf_counter() - start < 1.0


def test_yaml_merge_key_uses_an_alias_and_is_refused(tmp_path):
    path = tmp_path / "merge.yaml"
    path.write_text("x: &x {mass: 1.0}\nmechanism:\n  platform:\n    <<: *x\n")
    with pytest.raises(ConfigError, match="aliases"):
        read_mapping(path)


def test_plain_yaml_still_reads(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text("mechanism:\n  rods:\n    3:\n      A: 2.75e-3\n")
    assert read_mapping(path) == {"mechanism": {"rods": {"3": {"A": 2.75e-3}}}}


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("latin1.toml", "name = 'caf\xe9'".encode("latin-1"), "not UTF-8"),
        ("bom.yaml", b"\xff\xfe\x00", "not UTF-8"),
        ("deep.toml", ("a = " + "[" * 5000 + "]" * 5000).encode(), "nested too deeply"),
        ("deep.yaml", ("a: " + "[" * 5000 + "]" * 5000).encode(), "nested too deeply"),
        ("deep2.toml", ("a = " + "[" * 40 + "]" * 40).encode(), "nested too deeply"),
        ("list.yaml", b"- 1\n- 2\n", "expected a table"),
        ("syntax.toml", b"a = = 1", "not valid toml"),
        (  # a motion given where the case is asked for
            "trajectory.csv",
            b"t,z,alpha,beta\n0,1.24,0,0\n",
            r"a CSV file is not a case file \(TOML, YAML or JSON\); to run a sampled motion, "
            r"write a case with \[trajectory\] kind = \"csv\" and file = ",
        ),
    ],
)
def test_hostile_files_give_a_config_error(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ConfigError, match=message):
        load_case(path)


def test_a_yaml_syntax_error_is_one_line_naming_where(tmp_path):
    path = tmp_path / "indent.yaml"
    path.write_text("mechanism:\n  platform:\n    mass: 500\n   com: [0, 0, 0]\n")
    with pytest.raises(ConfigError) as err:
        load_case(path)
    text = str(err.value)
    assert "\n" not in text and "\\n" not in text and "^" not in text
    assert text == (
        f"{path}: not valid yaml: line 4, column 4: expected <block end>, but found "
        "'<block mapping start>' (while parsing a block mapping that starts at line 2, column 3)"
    )


def test_a_directory_or_missing_file(tmp_path):
    (tmp_path / "d.toml").mkdir()
    with pytest.raises(ConfigError, match="is a directory"):
        load_case(tmp_path / "d.toml")
    with pytest.raises(ConfigError, match="no such file"):
        load_case(tmp_path / "none.toml")


def test_an_unreadable_file(tmp_path):
    import os

    if os.geteuid() == 0:
        pytest.skip("root reads any file")
    path = tmp_path / "secret.toml"
    path.write_text("name = 'x'")
    path.chmod(0)
    with pytest.raises(ConfigError, match="cannot read"):
        load_case(path)


def test_every_problem_is_reported_each_naming_its_field():
    data = {
        "mechanism": {"platform": {"mass": "heavy", "com": [0.0, "x", 1.0]}},
        "trajectory": {"time": {"step": "fast"}},
        "plan": {"nodes": 1},
    }
    with pytest.raises(ConfigError) as err:
        validate_case(data, "c")
    lines = str(err.value).splitlines()
    assert len(lines) == 4
    for field in (
        "mechanism.platform.mass",
        "mechanism.platform.com[1]",
        "trajectory.time.step",
        "plan.nodes",
    ):
        assert any(line.startswith(f"c: {field}:") for line in lines), field


def test_echoed_values_and_the_number_of_problems_are_capped():
    huge = {"mechanism": {"platform": {"mass": [1.0] * 2_000_000}}}
    with pytest.raises(ConfigError) as err:
        validate_case(huge, "c")
    assert len(str(err.value)) < 3 * MAX_ECHO
    assert "mechanism.platform.mass" in str(err.value)
    many = {
        "mechanism": {"platform": {"inertia": None}, "masses": {str(i): "x" for i in range(99)}}
    }
    with pytest.raises(ConfigError) as err:
        validate_case(many, "c")
    lines = str(err.value).splitlines()
    assert len(lines) == MAX_ERRORS + 1 and "more problems" in lines[-1]


def test_plan_nodes_are_capped():
    validate_case({"plan": {"nodes": MAX_PLAN_NODES}})
    with pytest.raises(
        ConfigError, match=f"plan.nodes: input should be less than or equal to {MAX_PLAN_NODES}"
    ):
        validate_case({"plan": {"nodes": 10**9}})


def test_depth_cap_leaves_real_case_files_alone(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(
        "[mechanism.friction.axes.1z]\nmu_c = 0.1\n[mechanism.platform]\n"
        "inertia = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n"
    )
    load_case(path)
    assert MAX_DEPTH >= 8


@pytest.mark.parametrize(
    "name", ["../../escape", "/abs", "a/b", "a\\b", "..", ".hidden", "", "x" * 65, "a b", "é"]
)
def test_unsafe_names_are_refused(name):
    with pytest.raises(ConfigError, match="label: expected a plain name"):
        check_safe_name(name, "label")


@pytest.mark.parametrize("name", ["id", "plan-toppra", "dc.v2", "A_1", "x" * 64])
def test_plain_names_pass(name):
    assert check_safe_name(name, "label") == name


@pytest.mark.parametrize(
    ("plan", "message"),
    [
        ({"start": "abc"}, "case: plan.start: input should be a valid list, got 'abc'"),
        ({"goal": {"z": "x"}}, "case: plan.goal.z: input should be a valid number, got 'x'"),
        ({"via": [[1.25, 0, 0], {"beta": "q"}]}, "case: plan.via[1].beta: input should be"),
    ],
)
def test_a_bad_pose_gives_one_message_naming_the_field(plan, message):
    # a table is checked as a table, anything else as a list: never both messages
    with pytest.raises(ConfigError) as err:
        validate_case({"plan": plan})
    lines = str(err.value).splitlines()
    assert len(lines) == 1 and lines[0].startswith(message)


def test_poses_by_name_or_in_order_validate():
    cfg = validate_case(
        {"plan": {"start": {"z": 1.24, "alpha": 0, "beta": 0}, "goal": [1.28, 0.0, 0.0]}}
    )
    assert cfg.plan.start == {"z": 1.24, "alpha": 0.0, "beta": 0.0}
    assert cfg.plan.goal == [1.28, 0.0, 0.0]


def test_a_key_one_table_too_high_is_pointed_to_where_it_belongs():
    # "platform" is a key of [mechanism], not of the case: named with its table
    hint = r"platform: unknown key; did you mean 'mechanism.platform'\?"
    with pytest.raises(ConfigError, match=hint):
        validate_case({"platform": {"mass": 500.0}})
