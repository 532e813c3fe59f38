"""The report says which machine and bounds its verdicts are against, with units."""

from __future__ import annotations

import re
from pathlib import Path

from studies.cli import main

ROOT = Path(__file__).resolve().parents[2]

STUDY = """
[study]
name = "handed-on"
series = "none"
base = "base.toml"

[[analyses]]
kind = "inverse-dynamics"
allocations = ["dc", "qp"]

[sweep]
mode = "grid"
"mechanism.platform.mass" = [500.0, 600.0]
"limits.drive.4z" = [[-4000.0, 1900.0], [-4000.0, 2500.0]]
"""

BASE = """
[mechanism.friction]
model = "none"
[trajectory]
kind = "paper"
time = { start = 0.0, stop = 20.0, step = 0.5 }
[limits.drive]
2z = [-4000.0, 1800.0]
"""


def _text(path: Path) -> str:
    page = re.sub(r"<img[^>]*>", "", path.read_text())
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", page))


def test_the_report_names_the_machine_its_bounds_the_files_and_the_units(tmp_path):
    import hashlib

    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "s.toml").write_text(STUDY)
    code = main(["study", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), "--no-progress"])
    assert code in (0, 3)
    text = _text(tmp_path / "o" / "report.html")
    assert "Machine and limits" in text
    assert "preset wang2023): 3 DOF" in text and "redundancy r = 2" in text
    # the bounds as the first case has them, a swept one marked
    assert "drive 2z -4000 1800 " in text
    assert "drive 4z -4000 1900 varies over the cases (2 values)" in text
    assert "internal force ‖f_int‖ 500 " in text
    sha = hashlib.sha256((tmp_path / "base.toml").read_bytes()).hexdigest()
    assert f"base.toml {sha}" in text
    digest = __import__("json").loads((tmp_path / "o" / "study.json").read_text())["digest"]
    assert f"Study digest {digest}" in text
    # units: the ranking's metrics and the summary's columns
    assert "peak_drive_1z [N] inverse-dynamics" in text
    assert "mechanism.platform.mass [kg]" in text and "seconds [s]" in text
    # the first case as run, every default filled in: what the base file alone would not say
    page = (tmp_path / "o" / "report.html").read_text()
    block = page[page.index("The first case as run"):page.index("</details>")]
    import html as html_module
    import json as json_module

    resolved = json_module.loads(html_module.unescape(block[block.index("<pre>") + 5:
                                                             block.index("</pre>")]))
    assert {"mechanism", "trajectory", "limits", "allocation"} <= set(resolved)
    assert resolved["limits"]["drive"]["2z"] == [-4000.0, 1800.0]
    assert "friction" in json_module.dumps(resolved["mechanism"])


def test_the_first_case_as_run_leaves_out_the_tables_its_analyses_do_not_read():
    """A plan study runs the planned motion: the default trajectory the resolved case has
    would read as what it ran; an inverse-dynamics study plans nothing."""
    import json

    from studies.report_base import _first_case
    from studies.sweep import load_study

    plans = load_study(ROOT / "studies" / "examples" / "study_planning.toml")
    assert {a.kind for a in plans.analyses} == {"plan"}
    shown = json.loads(_first_case(plans)[1])
    assert "trajectory" not in shown and "plan" in shown
    ids = load_study(ROOT / "studies" / "examples" / "study_paper.toml")
    assert "plan" not in {a.kind for a in ids.analyses}
    shown = json.loads(_first_case(ids)[1])
    assert "trajectory" in shown and "plan" not in shown and "path" not in shown
