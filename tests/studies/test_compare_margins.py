"""``compare`` on r ≠ 2 draws margins.png (the λ feasible set is not planar), not polygon.png."""

from __future__ import annotations

from pathlib import Path

from tests._helpers import run

EXAMPLES = Path(__file__).resolve().parents[2] / "studies" / "examples"
PNG = b"\x89PNG\r\n\x1a\n"


def test_compare_on_3ppps_writes_margins_png_instead_of_the_polygon(tmp_path, capsys):
    out = tmp_path / "c"
    code, text, err = run(
        capsys, "compare", EXAMPLES / "3ppps.toml", "--methods", "dc,qp", "--out", out
    )
    assert code == 0, err
    assert "redundancy r = 3" in text, text
    png = (out / "margins.png").read_bytes()
    assert png.startswith(PNG) and len(png) > 10_000  # a drawn figure, not an empty file
    assert not (out / "polygon.png").exists()
    assert "margins.png" in text and "polygon.png" not in text
    for other in ("drives.png", "internal_force.png"):
        assert (out / other).read_bytes().startswith(PNG)
