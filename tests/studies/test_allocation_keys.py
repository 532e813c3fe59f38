"""One rule decides which [allocation] keys go to a method: a run's options and a row's config.

:func:`studies.case.allocation_options` (the options a run, a comparison or a
study row is given) and :func:`studies.analyses.row_config` (the case file that
reruns a study row) must agree, or a row's file would rerun it with other
options than the study used.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

import allocation
import studies.allocation_keys
from allocation import OPTIONS
from studies.allocation_keys import allocation_keys
from studies.analyses import row_config
from studies.case import allocation_options, build_case
from studies.config import validate_case
from studies.provenance import resolved_config

PAPER = {"kind": "paper", "time": {"start": 0.0, "stop": 0.2, "step": 0.1}}
#: A case's own method and the keys set for it (a case refuses a key its own method does
#: not read): keys other methods read too (weights, solver, scale) and keys they do not.
TABLES = [
    {"method": "qp", "solver": "osqp", "weights": {"2x": 3.0}, "layout": "block"},
    {"method": "polygon", "rule": "nearest", "scale": {"2x": 2.0}, "f_ref": "mp"},
    {"method": "wpinv", "weights": {"2x": 3.0}},
    {"method": "dc"},
]


def _given_to_options_for(monkeypatch, cfg, limits, method) -> dict[str, Any]:
    """The mapping allocation_options hands to ``options_for`` (not checked by it)."""
    seen: dict[str, Any] = {}
    monkeypatch.setattr(allocation, "options_for", lambda m, opts: seen.update(opts))
    allocation_options(cfg, limits, method)
    return seen


@pytest.mark.parametrize("table", TABLES, ids=lambda t: t["method"])
def test_a_rows_config_carries_the_keys_its_run_was_given(monkeypatch, table):
    cfg = validate_case({"trajectory": PAPER, "allocation": table}, "c")
    case = build_case(cfg, Path.cwd())
    config = resolved_config(case)
    for method in OPTIONS:
        given = _given_to_options_for(monkeypatch, cfg, case.limits, method)
        passed = {k: v for k, v in given.items() if k not in ("drive_bounds", "internal_force")}
        row = row_config(config, {"kind": "inverse-dynamics"}, method)["allocation"]
        assert row.pop("method") == method
        assert row == passed, method
        # the case's own method is given every key set; another only the keys it reads
        own = {k: v for k, v in table.items() if k != "method"}
        expected = (
            own
            if method == table["method"]
            else {k: v for k, v in own.items() if k in OPTIONS[method]}
        )
        assert passed == expected, method


def test_the_rule_is_one_function_both_callers_use(monkeypatch):
    cfg = validate_case({"trajectory": PAPER, "allocation": {"method": "qp"}}, "c")
    case = build_case(cfg, Path.cwd())
    config = resolved_config(case)
    marker = {"solver": "marker"}
    monkeypatch.setattr(studies.allocation_keys, "allocation_keys", lambda table, m: marker)
    assert row_config(config, {"kind": "compare"}, "mp")["allocation"] == {
        "method": "mp",
        **marker,
    }
    assert _given_to_options_for(monkeypatch, cfg, case.limits, "mp")["solver"] == "marker"


def test_the_own_method_is_given_a_key_it_does_not_read_so_it_is_refused_by_name():
    table = {"method": "qp", "rule": "center", "solver": "osqp"}
    assert allocation_keys(table, "qp") == {"rule": "center", "solver": "osqp"}
    assert allocation_keys(table, "polygon") == {"rule": "center"}
    assert allocation_keys(table, "mp") == {}


def test_a_key_left_null_is_not_set():
    assert allocation_keys({"method": "qp", "solver": None, "layout": "block"}, "qp") == {
        "layout": "block"
    }
    assert allocation_keys({"method": "qp", "solver": "osqp"}, "no-such-method") == {}
