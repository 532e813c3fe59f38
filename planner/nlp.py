"""A nonlinear program assembled from repeated constraint blocks, with per-block derivatives.

CasADi's automatic Hessian of a whole optimal-control problem is slow to build
(SX, several seconds for 100 nodes) or slow to evaluate (MX through ``map``).
Here every block's gradient, Jacobian and Lagrangian Hessian are built once on
its few local variables, evaluated over all instances with ``Function.map`` and
scattered into the global sparse matrices by constant assembly matrices.
Used by :mod:`planner.ocp`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass
class Block:
    """One kind of constraint rows (and objective terms), repeated over instances.

    ``rows(z, c, p)`` and ``obj(z, c, p)`` are SX expressions of the local
    variables z (nz,), per-instance constants c (nc,) and the parameters p;
    instance i takes z = x[index[i]].
    """

    name: str
    z: Any
    c: Any
    rows: Any
    obj: Any
    index: NDArray[np.intp]  # (n, nz)
    const: Array  # (n, nc)
    lo: Array  # (nr,) bounds, the same for every instance
    hi: Array
    row_names: list[str]
    row_scale: Array  # (nr,)
    nodes: NDArray[np.intp]  # (n,) node named in messages

    @property
    def n(self) -> int:
        """Number of instances."""
        return int(self.index.shape[0])


class StructuredNlp:
    """An NLP assembled from blocks, with derivatives built per block.

    CasADi's automatic Hessian of the whole problem is either slow to build
    (SX, several seconds for 100 nodes) or slow to evaluate (MX through
    ``map``). Here every block's gradient, Jacobian and Lagrangian Hessian are
    built symbolically once on its few local variables (SX), evaluated over
    all instances with ``Function.map`` and scattered into the global sparse
    matrices by one constant sparse assembly matrix (which also sums the
    contributions of a variable that appears in several blocks or twice in
    one).
    """

    def __init__(self, blocks: list[Block], n_x: int, p: Any, jit: bool) -> None:
        opts: dict[str, Any] = {}
        if jit:
            opts = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"]}}
        x = ca.MX.sym("x", n_x)
        P = ca.MX.sym("p", p.shape[0])
        lam_f = ca.MX.sym("lam_f")
        n_g = sum(b.n * b.rows.shape[0] for b in blocks)
        lam_g = ca.MX.sym("lam_g", n_g)
        g_parts: list[Any] = []
        f_total: Any = 0
        grad_cols: list[NDArray[np.intp]] = []
        grad_parts: list[Any] = []
        jac_rows: list[NDArray[np.intp]] = []
        jac_cols: list[NDArray[np.intp]] = []
        jac_parts: list[Any] = []
        hes_rows: list[NDArray[np.intp]] = []
        hes_cols: list[NDArray[np.intp]] = []
        hes_weight: list[Array] = []
        hes_parts: list[Any] = []
        offset = 0
        for b in blocks:
            nz, nr = b.z.shape[0], b.rows.shape[0]
            Z = ca.reshape(x[b.index.ravel().tolist()], nz, b.n)
            C = ca.DM(b.const.T) if b.const.size else ca.DM.zeros(0, b.n)
            sigma = ca.SX.sym("sigma")
            lam = ca.SX.sym("lam", nr)
            args = [b.z, b.c, p]
            ev = ca.Function(f"{b.name}_ev", args, [b.rows, b.obj], opts).map(b.n)
            rows, obj = ev(Z, C, P)
            g_parts.append(ca.vec(rows))
            f_total = f_total + ca.sum2(obj)
            # Gradient of the objective.
            grad = ca.gradient(b.obj, b.z)
            gr = ca.Function(f"{b.name}_grad", args, [grad], opts).map(b.n)
            grad_parts.append(ca.vec(gr(Z, C, P)))
            grad_cols.append(b.index.ravel())
            # Jacobian of the rows, its structural nonzeros.
            J: Any = ca.jacobian(b.rows, b.z)
            jr, jc = J.sparsity().get_triplet()
            jr, jc = np.asarray(jr, np.intp), np.asarray(jc, np.intp)
            jf = ca.Function(f"{b.name}_jac", args, [ca.vertcat(*J.nonzeros())], opts)
            jac_parts.append(ca.vec(jf.map(b.n)(Z, C, P)))
            inst = np.arange(b.n)[:, None]
            jac_rows.append((offset + inst * nr + jr[None, :]).ravel())
            jac_cols.append(b.index[:, jc].ravel())
            # Upper triangle of the Hessian of sigma obj + lamᵀ rows.
            H: Any = ca.triu(ca.hessian(sigma * b.obj + ca.dot(lam, b.rows), b.z)[0])
            hr, hc = H.sparsity().get_triplet()
            hr, hc = np.asarray(hr, np.intp), np.asarray(hc, np.intp)
            hf = ca.Function(
                f"{b.name}_hess", [*args, sigma, lam], [ca.vertcat(*H.nonzeros())], opts
            )
            L = ca.reshape(lam_g[offset : offset + b.n * nr], nr, b.n)
            hes_parts.append(ca.vec(hf.map(b.n)(Z, C, P, lam_f, L)))
            ga, gb = b.index[:, hr], b.index[:, hc]
            hes_rows.append(np.minimum(ga, gb).ravel())
            hes_cols.append(np.maximum(ga, gb).ravel())
            twice = (ga == gb) & (hr != hc)[None, :]
            hes_weight.append(np.where(twice, 2.0, 1.0).ravel())
            offset += b.n * nr
        g = ca.vertcat(*g_parts)
        grad_vec = ca.vertcat(*grad_parts)
        cols = np.concatenate(grad_cols)
        sp_grad, A_grad = assembly(cols, np.zeros_like(cols), None, (n_x, 1))
        grad_f = ca.densify(ca.sparsity_cast(ca.mtimes(A_grad, grad_vec), sp_grad))
        sp_J, A_J = assembly(np.concatenate(jac_rows), np.concatenate(jac_cols), None, (n_g, n_x))
        J_global = ca.sparsity_cast(ca.mtimes(A_J, ca.vertcat(*jac_parts)), sp_J)
        sp_H, A_H = assembly(
            np.concatenate(hes_rows),
            np.concatenate(hes_cols),
            np.concatenate(hes_weight),
            (n_x, n_x),
        )
        H_global = ca.sparsity_cast(ca.mtimes(A_H, ca.vertcat(*hes_parts)), sp_H)
        self.x, self.p, self.f, self.g = x, P, f_total, g
        self.grad_f = ca.Function(
            "grad_f", [x, P], [f_total, grad_f], ["x", "p"], ["f", "grad_f_x"]
        )
        self.jac_g = ca.Function("jac_g", [x, P], [g, J_global], ["x", "p"], ["g", "jac_g_x"])
        self.hess_lag = ca.Function(
            "hess_lag",
            [x, P, lam_f, lam_g],
            [H_global],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        )
        self.objective = ca.Function("objective", [x, P], [f_total])


def assembly(
    rows: NDArray[np.intp], cols: NDArray[np.intp], weight: Array | None, shape: tuple[int, int]
) -> tuple[Any, Any]:
    """Sparsity of the entries (rows, cols) and the matrix A that sums local values into it.

    Returns ``(sparsity, A)`` with A of shape (nnz, len(rows)): the nonzeros of
    the global matrix are ``A @ local_values``.
    """
    # np.unique sorts by column, then row: CasADi's (column-major) order of nonzeros.
    unique, position = np.unique(np.stack([cols, rows]), axis=1, return_inverse=True)
    sp = ca.Sparsity.triplet(shape[0], shape[1], unique[1].tolist(), unique[0].tolist())
    values = np.ones(rows.size) if weight is None else weight
    A = ca.DM(
        ca.Sparsity.triplet(
            int(unique.shape[1]),
            int(rows.size),
            position.ravel().tolist(),
            list(range(rows.size)),
        ),
        values,
    )
    return sp, A
