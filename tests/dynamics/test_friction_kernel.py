"""The compiled elastoplastic kernel against the pure-Python reference (dynamics/friction.py).

The kernel runs the reference's operations in the reference's order on the
reference's sub-step grid, so the two agree to round-off; on this machine they
agree bit for bit, and the tolerance below leaves room only for a libm or
compiler that rounds differently. Every branch of the step solve that a case
is meant to exercise is shown to run in the reference by tracing its lines
(a case that missed its branch would prove nothing).
"""

from __future__ import annotations

import inspect
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

import dynamics.friction as friction
import dynamics.friction_engine as friction_engine
from dynamics.friction import FrictionModel, FrictionParams, elastoplastic_force
from dynamics.friction_kernel import ElastoplasticMotion, _step, elastoplastic_forces
from posture_align.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
#: Agreement of kernel and reference: round-off of a few operations, relative.
RTOL = 1e-12
EP = FrictionParams(model=FrictionModel.ELASTOPLASTIC)
Array = NDArray[np.float64]

# Source lines of friction._backward_euler_step, by the branch they take.
SPRING = "return c"
SATURATED = "return u_sat"
STEP_ZONE = "return Z"
NEWTON = "return u - step"
BISECTION = "u_new = 0.5 * (lo + hi)"


@contextmanager
def lines_run(fn: Callable[..., Any]) -> Iterator[set[str]]:
    """Collect the source lines of ``fn`` (without comments) that run inside the block."""
    code = fn.__code__
    source, first = inspect.getsourcelines(fn)
    seen: set[str] = set()

    def local(frame: FrameType, event: str, arg: Any) -> Any:
        if event == "line":
            seen.add(source[frame.f_lineno - first].split("#")[0].strip())
        return local

    def calls(frame: FrameType, event: str, arg: Any) -> Any:
        return local if frame.f_code is code else None

    sys.settrace(calls)
    try:
        yield seen
    finally:
        sys.settrace(None)


def assert_same(got: Array, ref: Array) -> None:
    """Equal to round-off relative to the column's scale (a state crosses zero)."""
    scale = np.max(np.abs(ref), axis=0, initial=0.0)
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=RTOL * float(np.max(scale, initial=0.0)))


def reference(
    params: list[FrictionParams], t: Array, v: Array, N: Array, substeps: int = 1
) -> tuple[Array, Array]:
    """Column by column through the pure-Python reference."""
    cols = [
        elastoplastic_force(p, t, v[:, j], N[:, j], substeps=substeps)
        for j, p in enumerate(params)
    ]
    return np.stack([c[0] for c in cols], axis=1), np.stack([c[1] for c in cols], axis=1)


def wandering_motion(rng: np.random.Generator, n: int) -> tuple[Array, Array, Array]:
    """Uneven steps, velocity reversals, rests and varying loads; t, v (n,) and N (n,)."""
    t = np.cumsum(rng.uniform(1e-4, 2e-2, n))
    v = 0.03 * np.sin(7.0 * t) + rng.normal(0.0, 2e-3, n)
    v[rng.integers(0, n, n // 10)] = 0.0
    N = rng.uniform(0.0, 5000.0, n)
    return t, v, N


@pytest.mark.parametrize("substeps", [1, 2, 5])
def test_kernel_matches_the_reference_on_wandering_motions(substeps: int) -> None:
    rng = np.random.default_rng(10 + substeps)
    t, v, N = wandering_motion(rng, 700)
    params = [
        EP,
        replace(EP, z0=1.2e-5, sigma1=3e2),
        replace(EP, sigma0=1e8, mu_c=0.0),
        replace(EP, sigma0=2e4, k_ba=0.3, j_s=1.0, F_c0=4.0),
        replace(EP, z0=-8e-6, sigma2=0.0),  # same grid as EP: shares its group
    ]
    V = np.stack([v, -v, 0.5 * v[::-1], v, np.roll(v, 50)], axis=1)
    NN = np.stack([N, 0.5 * N, N[::-1], N, N], axis=1)
    with lines_run(friction._backward_euler_step) as seen:
        F_ref, z_ref = reference(params, t, V, NN, substeps)
    F, z = elastoplastic_forces(params, t, V, NN, substeps=substeps)
    assert {SPRING, SATURATED, NEWTON} <= seen  # every regime of a sliding bristle
    assert np.any(np.diff(np.sign(v)) != 0) and np.any(v == 0.0)  # reversals and rests
    assert_same(z, z_ref)
    assert_same(F, F_ref)


def test_rest_holds_the_state_exactly() -> None:
    t = np.linspace(0.0, 2.0, 401)
    v = np.where((t > 0.5) & (t < 1.2), 0.0, 0.01 * np.sin(3.0 * t))
    N = np.full_like(t, 3000.0)
    p = replace(EP, z0=-4e-6)
    F, z = elastoplastic_forces([p], t, v[:, None], N[:, None])
    rest = np.flatnonzero((t > 0.5) & (t < 1.2))
    assert np.all(v[rest] == 0.0) and v[rest[0] - 1] != 0.0
    assert np.all(z[rest, 0] == z[rest[0] - 1, 0])  # held from the last moving sample
    assert z[0, 0] == p.z0
    assert_same(F, reference([p], t, v[:, None], N[:, None])[0])


def test_empty_and_narrow_transition_zones() -> None:
    rng = np.random.default_rng(3)
    t, v, _ = wandering_motion(rng, 500)
    # mu_c N far above F_s: near rest |z_ss| < z_ba, the zone is empty (alpha a step);
    # k_ba a hair below 1: at speed the zone is narrower than 1e-12 |z_ss|.
    params = [replace(EP, mu_c=0.05), replace(EP, k_ba=1.0 - 1e-14, F_s=15.0)]
    N = np.stack([np.full_like(t, 2e4), np.full_like(t, 3000.0)], axis=1)
    V = np.stack([v, v], axis=1)
    with lines_run(friction._backward_euler_step) as seen:
        F_ref, z_ref = reference(params, t, V, N)
    F, z = elastoplastic_forces(params, t, V, N)
    assert STEP_ZONE in seen
    assert_same(z, z_ref)
    assert_same(F, F_ref)


def step_cases(rng: np.random.Generator, k: int) -> list[tuple[float, float, float, float]]:
    """Inputs (u_n, h|v|, |z_ss|, z_ba) of single steps, m: half anywhere, half at the zone's edge.

    A step that ends just past z_ba with a slide far longer than the bristle
    (h|v| >> |z_ss|) starts Newton where the half sine is flat, and it leaves
    the bracket: the bisection's case.
    """
    Z = 10.0 ** rng.uniform(-7.0, -3.0, k)
    zb = Z * rng.uniform(0.0, 1.0, k)
    hv = Z * 10.0 ** rng.uniform(-3.0, 3.0, k)
    u_n = Z * rng.uniform(-1.5, 1.5, k)
    edge = np.arange(k) % 2 == 1
    u_n[edge] = (zb - hv + (Z - zb) * 10.0 ** rng.uniform(-8.0, 2.0, k))[edge]
    return list(zip(u_n.tolist(), hv.tolist(), Z.tolist(), zb.tolist(), strict=True))


def test_step_solve_matches_including_newton_and_bisection() -> None:
    cases = step_cases(np.random.default_rng(4), 4000)
    args = (friction._ROOT_RTOL, friction._NARROW_ZONE, friction._NEGLIGIBLE_STATE)
    with lines_run(friction._backward_euler_step) as seen:
        ref = [friction._backward_euler_step(*x) for x in cases]
    got = [_step(*x, *args, friction._ROOT_MAXITER) for x in cases]
    assert {SPRING, SATURATED, NEWTON, BISECTION} <= seen
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=0.0)


def test_truncated_root_iterations_follow_the_same_path(monkeypatch: pytest.MonkeyPatch) -> None:
    # With two iterations the answer is mostly the iterate itself, not the
    # converged root: equal only if Newton, the bracket and the bisections
    # run alike.
    monkeypatch.setattr(friction, "_ROOT_MAXITER", 2)
    cases = step_cases(np.random.default_rng(5), 2000)
    args = (friction._ROOT_RTOL, friction._NARROW_ZONE, friction._NEGLIGIBLE_STATE)
    with lines_run(friction._backward_euler_step) as seen:
        ref = [friction._backward_euler_step(*x) for x in cases]
    got = [_step(*x, *args, 2) for x in cases]
    converged = [_step(*x, *args, 200) for x in cases]
    assert BISECTION in seen
    assert sum(a != b for a, b in zip(got, converged, strict=True)) > 100  # truncation bites
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=0.0)


def test_a_motion_set_up_once_integrates_many_loads_as_the_reference() -> None:
    # The friction fixed point calls forces() once per iteration on one motion:
    # each call must be the reference's for its loads, whatever came before.
    rng = np.random.default_rng(21)
    t, v, N = wandering_motion(rng, 400)
    params = [EP, replace(EP, sigma0=2e4, k_ba=0.3), replace(EP, z0=-4e-6)]  # two grids
    V = np.stack([v, -v, np.roll(v, 7)], axis=1)
    V[0] = [0.0, 0.02, -0.01]  # a start at rest and two in motion (the start rate)
    loads = [np.stack([N, 0.3 * N, N[::-1]], axis=1), np.stack([N[::-1], N, 2.0 * N], axis=1)]
    motion = ElastoplasticMotion(params, t, V, substeps=2)
    first = motion.forces(loads[0])
    for NN in (*loads, loads[0]):
        F, z = motion.forces(NN)
        F_ref, z_ref = reference(params, t, V, NN, 2)
        assert_same(F, F_ref)
        assert_same(z, z_ref)
    np.testing.assert_array_equal(motion.forces(loads[0])[0], first[0])
    with pytest.raises(ConfigError, match="N has non-finite entries"):
        motion.forces(np.full(V.shape, np.nan))


def test_short_motions_and_no_axes() -> None:
    p = replace(EP, z0=2e-6)
    F, z = elastoplastic_forces([p], [0.0], [[0.01]], [[100.0]])
    F_ref, z_ref = elastoplastic_force(p, [0.0], [0.01], [100.0])
    assert z[0, 0] == z_ref[0] == p.z0
    assert_same(F[:, 0], F_ref)
    F, z = elastoplastic_forces([], np.linspace(0.0, 1.0, 5), np.zeros((5, 0)), 0.0)
    assert F.shape == z.shape == (5, 0)


def test_inputs_are_checked_as_by_the_reference() -> None:
    t = np.linspace(0.0, 1.0, 5)
    with pytest.raises(ConfigError, match="N has negative entries"):
        elastoplastic_forces([EP], t, np.zeros((5, 1)), -1.0)
    with pytest.raises(ConfigError, match="substeps = 0"):
        elastoplastic_forces([EP], t, np.zeros((5, 1)), 1.0, substeps=0)
    with pytest.raises(ValueError, match=r"expected \(n, 2\)"):
        elastoplastic_forces([EP, EP], t, np.zeros((5, 1)), 1.0)


def _loaded_after(statement: str) -> bool:
    """Whether a fresh interpreter has imported numba after ``statement``."""
    code = f"import sys\n{statement}\nprint('numba' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    return out.stdout.split()[-1] == "True"


def test_numba_is_imported_only_once_stateful_friction_would_pay_for_it() -> None:
    # Every outcome is checked, so the probe itself can fail.
    run = (
        "import numpy as np; import dynamics.friction_engine as engine; {budget}"
        "from dynamics.newton_euler import inverse_dynamics; "
        "from dynamics.mechanism import without_friction; from dynamics.presets import wang2023; "
        "from dynamics.trajectory import Trajectory; m = {mech}; t = np.linspace(0, 1, 5); "
        "q = np.tile([1.24, 0.0, 0.0], (5, 1)); q[:, 0] += 0.01 * t; "
        "inverse_dynamics(m, Trajectory.from_arrays(t, q, np.gradient(q, t, axis=0), 0 * q))"
    )
    help_ = (
        "from studies.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
    )
    assert not _loaded_after(help_)
    assert not _loaded_after("import posture_align, dynamics.newton_euler, planner.toppra_")
    assert not _loaded_after(run.format(budget="", mech="without_friction(wang2023())"))
    # a short stateful integration stays in Python; past the budget the kernel loads
    assert not _loaded_after(run.format(budget="", mech="wang2023()"))
    assert _loaded_after(run.format(budget="engine.PYTHON_STEP_BUDGET = 0; ", mech="wang2023()"))


def test_engine_gives_the_reference_values_either_way(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(6)
    t, v, N = wandering_motion(rng, 300)
    params = [EP, replace(EP, z0=3e-6, sigma0=1e7)]
    V, NN = np.stack([v, -v], axis=1), np.stack([N, N[::-1]], axis=1)
    kernel = elastoplastic_forces(params, t, V, NN, substeps=2)[0]
    monkeypatch.setattr(friction_engine, "_python_steps", 0)  # and restored after
    assert_same(friction_engine.stateful_friction_forces(params, t, V, NN, 2), kernel)
    assert friction_engine._python_steps == 0  # the kernel is loaded here: used at once
    # As in a process that has not loaded the kernel, under its budget:
    monkeypatch.setattr(friction_engine, "_KERNEL", "not.loaded")
    python = friction_engine.stateful_friction_forces(params, t, V, NN, 2)
    assert friction_engine._python_steps == 299 * 2 * 2
    np.testing.assert_array_equal(python, reference(params, t, V, NN, 2)[0])
    assert_same(python, kernel)
    monkeypatch.setattr(friction_engine, "PYTHON_STEP_BUDGET", friction_engine._python_steps)
    assert_same(friction_engine.stateful_friction_forces(params, t, V, NN, 2), kernel)
    assert friction_engine._python_steps == 299 * 2 * 2  # past the budget: the kernel
    # POSTURE_ALIGN_NUMPY=1 (COMPILED False): the reference, the kernel loaded or not
    monkeypatch.setattr(friction_engine.allocation_kernels, "COMPILED", False)
    monkeypatch.setattr(friction_engine, "_KERNEL", "dynamics.friction_kernel")
    forced = friction_engine.stateful_friction_forces(params, t, V, NN, 2)
    assert friction_engine._python_steps == 2 * 299 * 2 * 2
    np.testing.assert_array_equal(forced, python)
