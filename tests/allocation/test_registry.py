"""The lazy strategy registry (allocation/registry.py, allocation/__init__.py)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

import allocation
from allocation import ALLOCATORS, OPTIONS, LazyRegistry, get_allocator
from posture_align.errors import ConfigError, SolverError

KNOWN = ("mp", "wpinv", "dc", "dc-full", "qp", "minmax", "polygon")


def _python(code: str) -> str:
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


# That importing the driver loads no backend is checked with the facade in tests/test_api.py.


def test_importing_the_registry_imports_no_strategy():
    code = """
        import sys
        import allocation
        assert list(allocation.ALLOCATORS)
        print(sorted(m for m in sys.modules if m.startswith("allocation.")
                     and m.split(".")[1] in ("mp", "wpinv", "dc", "dc_full", "qp", "minmax",
                                             "polygon", "planar")))
    """
    assert _python(code) == "[]"


def test_keys_are_known_up_front_and_values_are_the_strategies():
    assert tuple(ALLOCATORS) == KNOWN
    assert tuple(OPTIONS) == KNOWN
    from allocation import qp

    assert ALLOCATORS["qp"] is qp.allocate
    assert "qp" in ALLOCATORS.loaded()


def test_registry_is_read_only():
    with pytest.raises(TypeError):
        ALLOCATORS["mine"] = lambda problem, options: None  # type: ignore[index]
    assert not hasattr(ALLOCATORS, "update")


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(ConfigError, match="known: mp, wpinv, dc, dc-full, qp, minmax, polygon"):
        get_allocator("magic")
    assert ALLOCATORS.get("magic") is None
    assert "magic" not in ALLOCATORS


def test_a_missing_backend_names_the_package(tmp_path, monkeypatch):
    (tmp_path / "needs_a_backend.py").write_text(
        "import not_a_real_backend_xyz\nallocate = None\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    reg: LazyRegistry[object] = LazyRegistry(
        {"fancy": "needs_a_backend:allocate"}, field="allocation.method"
    )
    with pytest.raises(SolverError, match="'fancy' needs the package 'not_a_real_backend_xyz'"):
        reg["fancy"]
    assert reg.loaded() == ()


def test_entries_must_name_module_and_attribute():
    with pytest.raises(ValueError, match="module:attribute"):
        LazyRegistry({"x": "allocation.mp"}, field="allocation.method")


def test_public_names_are_exported():
    for name in ("QpOptions", "MinmaxOptions", "PolygonOptions", "WpinvOptions", "LazyRegistry"):
        assert name in allocation.__all__
