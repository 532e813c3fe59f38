"""Property-based: whatever a case, study or CSV file holds, the CLI exits 0, 2 or 3.

Each example writes a file and runs :func:`studies.cli.main` in-process; any
exception escaping it (a traceback for the user) fails the test. The time
grids are small and the examples few, so the suite stays within ~30 s.
"""

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any
from unittest import mock

import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from studies.cli import main

#: Exit codes a user may see: ok, bad input, infeasible.
ALLOWED = {0, 2, 3}
#: Examples per test; ``POSTURE_ALIGN_FUZZ_EXAMPLES=1000`` for a deeper local search.
SETTINGS = settings(
    max_examples=int(os.environ.get("POSTURE_ALIGN_FUZZ_EXAMPLES", "100")),
    deadline=None,
    database=None,  # no .hypothesis folder in the work tree; failures print their example
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
#: A small grid put under every case, so that a valid case runs in milliseconds.
SMALL_TIME = {"start": 0.0, "stop": 0.2, "step": 0.05}

KEYS = [
    "mechanism",
    "platform",
    "mass",
    "com",
    "inertia",
    "rods",
    "3",
    "A",
    "E",
    "masses",
    "1z",
    "friction",
    "model",
    "mu_c",
    "axes",
    "external",
    "force",
    "trajectory",
    "kind",
    "time",
    "start",
    "stop",
    "step",
    "z",
    "alpha",
    "beta",
    "file",
    "allocation",
    "method",
    "rule",
    "limits",
    "drive",
    "2z",
    "stroke",
    "plan",
    "nodes",
    "grid",
    "path",
    "points",
    "dynamics",
    "max_iter",
    "verify",
    "measured",
    "name",
    "preset",
    "gravity",
    "weights",
]
#: Numbers chosen so that no valid grid gets large (an arbitrary float step could).
NUMBERS = st.sampled_from(
    [
        0,
        1,
        2,
        3,
        -1,
        10**9,
        0.0,
        -0.0,
        0.05,
        0.2,
        1.0,
        1.24,
        -1.5,
        561.0,
        1e-300,
        1e300,
        math.inf,
        -math.inf,
        math.nan,
    ]
)
TEXT = st.one_of(
    st.sampled_from(
        [
            "dc",
            "mp",
            "qp",
            "polygon",
            "paper",
            "expression",
            "csv",
            "none",
            "coulomb",
            "wang2023",
            "sin(t)",
            "t",
            "0",
            "1.24",
            "../x",
            "",
        ]
    ),
    st.text(max_size=12),
)
SCALARS = st.one_of(NUMBERS, TEXT, st.booleans(), st.none())
KEY = st.one_of(st.sampled_from(KEYS), st.text(max_size=6))


def values(max_leaves: int = 12) -> st.SearchStrategy[Any]:
    return st.recursive(
        SCALARS,
        lambda inner: st.one_of(
            st.lists(inner, max_size=4), st.dictionaries(KEY, inner, max_size=4)
        ),
        max_leaves=max_leaves,
    )


MAPPINGS = st.dictionaries(KEY, values(), max_size=5)


def merged(small: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    """``data`` over ``small``, table by table."""
    out = dict(small)
    for k, v in data.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merged(out[k], v)
        else:
            out[k] = v
    return out


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        if isinstance(v, float) and math.isnan(v):
            return "nan"
        if isinstance(v, float) and math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        items = [f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items() if x is not None]
        return "{ " + ", ".join(items) + " }"
    raise TypeError(type(v))


def to_toml(data: dict[str, Any]) -> str:
    """A TOML document of ``data`` (inline tables; None dropped, TOML has no null)."""
    return "".join(
        f"{json.dumps(str(k))} = {toml_value(v)}\n" for k, v in data.items() if v is not None
    )


def run(args: list[str]) -> int:
    code = main(args)
    event(f"exit {code}")
    assert code in ALLOWED, (code, args)
    return code


def inverse_dynamics(folder: Path, name: str, content: str | bytes) -> int:
    path = folder / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8", errors="surrogatepass")
    return run(["inverse-dynamics", str(path), "--out", str(folder / "out"), "--no-plots"])


@SETTINGS
@given(data=MAPPINGS, as_yaml=st.booleans())
def test_random_case_mappings(data, as_yaml, capsys):
    case = merged({"trajectory": {"time": SMALL_TIME}}, data)
    with tempfile.TemporaryDirectory() as tmp:
        if as_yaml:
            inverse_dynamics(Path(tmp), "c.yaml", yaml.safe_dump(case, allow_unicode=True))
        else:
            inverse_dynamics(Path(tmp), "c.toml", to_toml(case))
    capsys.readouterr()


@SETTINGS
@given(content=st.binary(max_size=200), suffix=st.sampled_from([".toml", ".yaml", ".yml"]))
def test_random_bytes(content, suffix, capsys):
    with tempfile.TemporaryDirectory() as tmp:
        inverse_dynamics(Path(tmp), f"c{suffix}", content)
    capsys.readouterr()


EXPRESSION = st.lists(
    st.sampled_from(
        [
            "t",
            "1.24",
            "0.01",
            "0.5",
            "2",
            "1e308",
            "-",
            "+",
            "*",
            "/",
            "**",
            "(",
            ")",
            "sin(",
            "cos(",
            "exp(",
            "sqrt(",
            "log(",
            "abs(",
            "pi",
            ",",
            "__import__",
            "'os'",
            "[",
            "]",
            ".",
            "x",
            "lambda",
            ":",
            "if",
            "9" * 30,
        ]
    ),
    min_size=1,
    max_size=10,
).map(" ".join)


@SETTINGS
@given(
    z=st.one_of(EXPRESSION, st.sampled_from(["sin(t)", "t**2", "exp(-t)", "1/(t+1)", "0"])),
    alpha=st.one_of(st.just("0"), st.just("0.01*sin(2*pi*t)"), EXPRESSION),
    beta=st.just("0"),
)
def test_trajectory_expressions(z, alpha, beta, capsys):
    case = {
        "trajectory": {
            "kind": "expression",
            "time": SMALL_TIME,
            "z": f"1.24 + 0.01*({z})",
            "alpha": alpha,
            "beta": beta,
        },
    }
    with tempfile.TemporaryDirectory() as tmp:
        inverse_dynamics(Path(tmp), "c.toml", to_toml(case))
    capsys.readouterr()


CELL = st.one_of(
    st.sampled_from(["0", "0.0", "1.24", "1.25", "0.001", "-0", "nan", "inf", "", "x", "1e400"]),
    st.floats(min_value=-2, max_value=2).map(repr),
)
HEADER = st.one_of(
    st.just("t,z,alpha,beta"),
    st.lists(st.sampled_from(["t", "z", "alpha", "beta", "x", ""]), max_size=5).map(",".join),
)


@SETTINGS
@given(
    header=HEADER,
    rows=st.lists(st.lists(CELL, min_size=0, max_size=5), max_size=25),
    plausible=st.booleans(),
    n=st.integers(0, 30),
    spoil=st.lists(st.tuples(st.integers(0, 29), st.integers(0, 3), CELL), max_size=2),
)
def test_csv_trajectory_files(header, rows, plausible, n, spoil, capsys):
    if plausible:  # time increasing, z near home, a cell or two spoilt
        header = "t,z,alpha,beta"
        rows = [[repr(0.05 * k), repr(1.24 + 0.001 * math.sin(k)), "0.0", "0.0"] for k in range(n)]
        for k, j, cell in spoil:
            if k < len(rows):
                rows[k][j] = cell
    lines = [header, *(",".join(row) for row in rows)]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "traj.csv").write_text("\n".join(lines) + "\n")
        inverse_dynamics(
            folder, "c.toml", to_toml({"trajectory": {"kind": "csv", "file": "traj.csv"}})
        )
    capsys.readouterr()


def _serial(items, workers, on_done):
    """The local pool, in this process: the study's own checks, without process start-up."""
    from studies.executor import run_one

    for item in items:
        on_done(run_one(item))


STUDY_KEYS = st.sampled_from(["study", "base", "analyses", "sweep", "name", "x"])


@SETTINGS
@given(
    header=st.dictionaries(
        st.sampled_from(["name", "base", "description", "x"]), SCALARS, max_size=3
    ),
    analyses=st.lists(
        st.dictionaries(
            st.sampled_from(["kind", "allocations", "method", "label"]),
            st.one_of(
                st.sampled_from(["inverse-dynamics", "compare", "plan", "toppra", "dc", "x"]),
                st.lists(
                    st.sampled_from(
                        ["dc", "mp", "polygon:center", "polygon:x", "free", "../x", "nope"]
                    ),
                    max_size=3,
                ),
                TEXT,
            ),
            max_size=4,
        ),
        max_size=2,
    ),
    sweep=st.dictionaries(
        st.sampled_from(
            [
                "mode",
                "mechanism.platform.mass",
                "mechanism.rods.3.A",
                "a..b",
                "trajectory.z",
                "limits.drive.2z",
            ]
        ),
        st.one_of(SCALARS, st.lists(SCALARS, max_size=3)),
        max_size=3,
    ),
    extra=st.dictionaries(STUDY_KEYS, values(6), max_size=2),
)
def test_random_study_files(header, analyses, sweep, extra, capsys):
    study = {
        "study": header,
        "base": {"trajectory": {"time": SMALL_TIME}, "mechanism": {"friction": {"model": "none"}}},
        "analyses": analyses,
        "sweep": sweep,
        **extra,
    }
    with tempfile.TemporaryDirectory() as tmp, mock.patch("studies.executor.run_local", _serial):
        path = Path(tmp) / "s.toml"
        path.write_text(to_toml(study), encoding="utf-8", errors="surrogatepass")
        code = main(["study", str(path), "--out", str(Path(tmp) / "out"), "--no-progress"])
        event(f"exit {code}")
        assert code in {0, 1, 2, 3}  # 1: a case failed (recorded in summary.csv)
    capsys.readouterr()
