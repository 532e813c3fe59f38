"""The compiled linear-allocation kernels against the numpy reference they replace.

:mod:`allocation.kernels` does the reference's operations in its order, per
sample: the forces are the reference's bit for bit, on random platform
matrices of several layouts, weight shapes, sample counts (a block's
remainder) and singular samples; the norms differ only by the order of a
sum of squares. And numba loads only when a kernel runs.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from allocation import kernels
from allocation.linear import internal_force_norm, weighted_pinv
from allocation.platform_matrix import PlatformMatrix

ROOT = Path(__file__).resolve().parents[2]
#: Component layouts (positioner, axis): the paper's 8 unknowns, every component
#: of three positioners (3ppps) and of four (4ppps), an irregular rank-6 one.
LAYOUTS = {
    "paper": [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2), (2, 2), (3, 2)],
    "3ppps": [(p, e) for p in range(3) for e in range(3)],
    "4ppps": [(p, e) for p in range(4) for e in range(3)],
    "irregular": [(0, 2), (1, 2), (2, 2), (0, 0), (1, 1), (2, 0), (2, 1)],
}
#: Sample counts: one, less than a block, several blocks and a remainder.
COUNTS = (1, 37, 3 * kernels.BLOCK + 5)
#: A sum of at most 12 non-negative terms in another order: within 12 ε of each other.
SUM_RTOL = 12 * np.finfo(float).eps


def random_matrix(layout: str, n: int, seed: int = 0) -> PlatformMatrix:
    rng = np.random.default_rng(seed)
    comp = np.array([3 * p + e for p, e in LAYOUTS[layout]])
    npos = int(comp.max()) // 3 + 1
    return PlatformMatrix(rng.uniform(-0.6, 0.6, (n, npos, 3)), comp // 3, comp % 3)


def reference(fn, *args):
    saved = kernels.COMPILED
    kernels.COMPILED = False
    try:
        return fn(*args)
    finally:
        kernels.COMPILED = saved


@pytest.fixture(autouse=True)
def compiled(monkeypatch):
    monkeypatch.setattr(kernels, "COMPILED", True)
    monkeypatch.setattr(kernels, "MIN_SAMPLES", 0)  # every size compiled


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("n", COUNTS)
@pytest.mark.parametrize("shape", ["per sample", "per component"])
def test_weighted_pinv_is_the_reference_bit_for_bit(layout, n, shape):
    G = random_matrix(layout, n)
    rng = np.random.default_rng(1)
    k = rng.uniform(0.2, 5.0, (n, G.m) if shape == "per sample" else (G.m,))
    w = rng.normal(size=(n, 6)) * 1e3
    f = weighted_pinv(G, w, k)
    expected = reference(weighted_pinv, G, w, k)
    assert f.shape == (n, G.m) and np.all(np.isfinite(f))
    np.testing.assert_array_equal(f, expected)
    # and it solves G f = w (the reference could be wrong alike)
    np.testing.assert_allclose(G.matvec_soa(f.T), w.T, atol=1e-9 * np.abs(w).max())


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("n", COUNTS)
def test_internal_force_and_residual_are_the_reference_to_round_off(layout, n):
    from allocation.problem import AllocationProblem

    G = random_matrix(layout, n, seed=2)
    rng = np.random.default_rng(3)
    f = rng.normal(size=(n, G.m)) * 1e3
    w = rng.normal(size=(n, 6)) * 1e3
    f_int = internal_force_norm(G, f)
    # the vector (I − G⁺ G) f is the same bit for bit; its sum of squares (m ≤ 12
    # non-negative terms) may be summed in another order: ≤ 12 ε relative
    np.testing.assert_allclose(f_int, reference(internal_force_norm, G, f), rtol=SUM_RTOL, atol=0)
    assert np.all(f_int > 0.0) if G.m > 6 else np.allclose(f_int, 0.0, atol=1e-9 * 1e3)
    problem = AllocationProblem(
        matrix=G,
        w=w,
        compliance=np.ones((n, G.m)),
        drive_matrix=np.zeros((0, G.m)),
        drive_offset=np.zeros((n, 0)),
        matrix_full=G,
        w_full=w,
        compliance_full=np.ones((n, G.m)),
        unknown=np.arange(G.m),
        known_value=np.zeros((n, G.m)),
        passive=np.zeros(0, dtype=np.intp),
        component_names=tuple(f"c{c}" for c in range(G.m)),
        actuator_names=(),
        t=np.arange(n, dtype=float),
    )
    np.testing.assert_allclose(
        problem.residual(f), reference(problem.residual, f), rtol=SUM_RTOL, atol=0
    )


def test_a_singular_sample_is_nan_as_in_the_reference():
    G = random_matrix("3ppps", 2 * kernels.BLOCK)
    lever = G.lever.copy()
    lever[5] = 0.0  # every lever arm zero: no moment rows, G K Gᵀ singular
    G = PlatformMatrix(lever, G.positioner, G.axis)
    w = np.random.default_rng(4).normal(size=(G.n, 6))
    f = weighted_pinv(G, w, np.ones(G.m))
    expected = reference(weighted_pinv, G, w, np.ones(G.m))
    np.testing.assert_array_equal(np.isnan(f), np.isnan(expected))
    assert np.all(np.isnan(f[5])) and np.all(np.isfinite(np.delete(f, 5, axis=0)))
    np.testing.assert_array_equal(np.delete(f, 5, axis=0), np.delete(expected, 5, axis=0))
    f_int = internal_force_norm(G, np.ones((G.n, G.m)))
    assert np.isnan(f_int[5]) and np.all(np.isfinite(np.delete(f_int, 5)))


def test_numba_loads_only_when_a_kernel_runs():
    probe = (
        "import sys, numpy as np; import allocation.linear, allocation.kernels, "
        "dynamics.newton_euler; from studies.cli import build_parser; build_parser(); "
        "print('numba' in sys.modules); "
        "from allocation.platform_matrix import PlatformMatrix; "
        "G = PlatformMatrix(np.ones((3, 3, 3)), np.array([0, 0, 0, 1, 1, 1, 2]), "
        "np.array([0, 1, 2, 0, 1, 2, 2])); "
        "allocation.linear.weighted_pinv(G, np.ones((3, 6)), np.ones(7)); "
        "print('numba' in sys.modules); allocation.kernels.MIN_SAMPLES = 3; "
        "allocation.linear.weighted_pinv(G, np.ones((3, 6)), np.ones(7)); "
        "print('numba' in sys.modules)"
    )
    env = {k: v for k, v in os.environ.items() if k != "POSTURE_ALIGN_NUMPY"}
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT,
        env=env,
    )
    # below MIN_SAMPLES (3 < 50 000) the numpy path runs: numba loads with the first kernel
    assert out.stdout.split() == ["False", "False", "True"]


def test_the_numpy_path_runs_below_the_threshold(monkeypatch):
    monkeypatch.setattr(kernels, "MIN_SAMPLES", 10)
    assert not kernels.compiled(9) and kernels.compiled(10)
    monkeypatch.setattr(kernels, "COMPILED", False)
    assert not kernels.compiled(10**9)


def test_every_kernel_is_compiled_once_one_runs():
    # a kernel left a Python function would give the same numbers, 100 × slower
    weighted_pinv(random_matrix("paper", 3), np.ones((3, 6)), np.ones(8))
    names = [n for n in vars(kernels) if n.startswith("_") and n.endswith("_c")]
    assert len(names) >= 6
    assert all(hasattr(getattr(kernels, n), "py_func") for n in names), names


@pytest.mark.parametrize(
    ("value", "numpy_only"),
    [("", False), ("0", False), ("off", False), ("False", False), ("1", True), ("YES", True)],
)
def test_the_numpy_switch_reads_its_words(value, numpy_only):
    assert kernels._numpy_only(value) is numpy_only


def test_a_misspelt_numpy_switch_is_refused_naming_it():
    from posture_align.errors import ConfigError

    with pytest.raises(ConfigError, match="POSTURE_ALIGN_NUMPY = 'maybe': expected 1/true"):
        kernels._numpy_only("maybe")


def test_a_misspelt_numpy_switch_is_one_line_and_exit_2_on_the_command_line(tmp_path):
    import subprocess
    import sys

    env = {**os.environ, "POSTURE_ALIGN_NUMPY": "maybe"}
    done = subprocess.run(
        [sys.executable, "-m", "studies.cli", "inverse-dynamics", "--out", str(tmp_path / "o")],
        capture_output=True, text=True, env=env, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "error: POSTURE_ALIGN_NUMPY = 'maybe': expected 1/true/yes/on (the numpy reference "
        "everywhere) or 0/false/no/off (the compiled kernels where they pay)"
    ]


def test_a_kernel_compiles_uncached_where_no_cache_can_be_written(monkeypatch):
    """A read-only install and home: numba refuses cache=True; the kernel still runs.

    numba's refusal is simulated (its message, from numba.core.caching); the
    real one was seen in a read-only mount of the package.
    """
    import numba

    real = numba.njit
    calls = []

    def njit(*args, **options):
        calls.append(options.get("cache", False))
        if options.get("cache"):
            raise RuntimeError("cannot cache function '_twice': no locator available for file")
        return real(*args, **options)

    monkeypatch.setattr(numba, "njit", njit)

    def _twice(x):
        return 2.0 * x

    twice = kernels.njit_cached(_twice, error_model="numpy")
    assert twice(1.5) == 3.0 and calls == [True, False]

    def other(*args, **options):  # any other RuntimeError is not swallowed
        raise RuntimeError("something else")

    monkeypatch.setattr(numba, "njit", other)
    with pytest.raises(RuntimeError, match="something else"):
        kernels.njit_cached(_twice)


def test_a_compiled_from_block_lowers_the_threshold_for_its_thread_only(monkeypatch):
    import threading

    monkeypatch.setattr(kernels, "MIN_SAMPLES", 50_000)  # the module's own (autouse sets 0)
    small = kernels.MIN_SAMPLES - 1
    assert not kernels.compiled(small)
    seen = []
    with kernels.compiled_from(0):
        assert kernels.compiled(small) and kernels.compiled(1)
        other = threading.Thread(target=lambda: seen.append(kernels.compiled(small)))
        other.start()
        other.join()
        with kernels.compiled_from(None):  # None: MIN_SAMPLES again, then restored
            assert not kernels.compiled(small)
        assert kernels.compiled(small)
    assert seen == [False]
    assert not kernels.compiled(small)
    with pytest.raises(RuntimeError), kernels.compiled_from(0):
        raise RuntimeError("a failing case")
    assert not kernels.compiled(small)  # restored on the way out of an error
    monkeypatch.setattr(kernels, "COMPILED", False)  # POSTURE_ALIGN_NUMPY=1 still wins
    with kernels.compiled_from(0):
        assert not kernels.compiled(kernels.MIN_SAMPLES)
