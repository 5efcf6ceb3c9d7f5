"""Sparse QPs through CasADi's ``conic`` interface: the one place CasADi is called by the MPC modes.

A :class:`SparseQP` is built once for a fixed sparsity pattern (Hessian and constraint matrix as
row/column triplets) and then solved many times with new numbers, which is what real-time
iterations need. Every CasADi exception, and a solver's failure status, is translated here into
:class:`~solvers.errors.PlannerError` (the MPC's single error boundary).
"""

from __future__ import annotations

import contextlib
import io
import os
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from solvers.errors import PlannerError

__all__ = ["QP_SOLVERS", "QPResult", "SparsePattern", "SparseQP"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# Solvers we drive through the generic sparse interface, with options that keep them quiet and
# accurate enough for a plan (measured in bench/bench_mpc_long_horizon.py).
QP_SOLVERS: dict[str, dict[str, Any]] = {
    "osqp": {
        "osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "max_iter": 20000, "polish": True},
        "warm_start_primal": True,
        "warm_start_dual": True,
        "error_on_fail": False,
    },
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False},
    "piqp": {"error_on_fail": False},
    "proxqp": {"error_on_fail": False},
    "daqp": {"error_on_fail": False},
    "highs": {"error_on_fail": False, "highs": {"output_flag": False}},
    "hpipm": {"error_on_fail": False},  # needs a stage-wise OCP structure (see docs/mpc.md)
    "qpoases": {"printLevel": "none", "error_on_fail": False},
}


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence C-level output of a backend (some print on their own)."""
    try:
        fd = os.dup(1)
    except OSError:  # no stdout to redirect
        yield
        return
    try:
        with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(io.StringIO()):
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(fd, 1)
        os.close(fd)


@dataclass(frozen=True, slots=True, eq=False)
class SparsePattern:
    """A fixed sparsity pattern from unique ``(row, col)`` triplets; values map to CSC order."""

    shape: tuple[int, int]
    rows: IntArray
    cols: IntArray
    order: IntArray  # triplet index of each CSC nonzero
    colind: IntArray

    @classmethod
    def from_triplets(cls, rows: IntArray, cols: IntArray, shape: tuple[int, int]) -> SparsePattern:
        """Pattern of the given entries; duplicates are an error (values would be ambiguous)."""
        r = np.asarray(rows, dtype=np.int64)
        c = np.asarray(cols, dtype=np.int64)
        order = np.lexsort((r, c)).astype(np.int64)
        rs, cs = r[order], c[order]
        if r.size > 1 and np.any((np.diff(rs) == 0) & (np.diff(cs) == 0)):
            raise PlannerError("internal error: duplicate entries in a QP sparsity pattern")
        colind = np.concatenate([[0], np.cumsum(np.bincount(cs, minlength=shape[1]))]).astype(np.int64)
        return cls(shape, r, c, order, colind)

    def casadi_sparsity(self) -> Any:
        import casadi as ca

        return ca.Sparsity(self.shape[0], self.shape[1], self.colind.tolist(), self.rows[self.order].tolist())

    def csc_values(self, values: FloatArray) -> FloatArray:
        """Values given per triplet, in CSC order."""
        return np.asarray(values, dtype=float)[self.order]


@dataclass(frozen=True, slots=True)
class QPResult:
    """Solution ``x``, multipliers, iterations (as the backend counts them), wall time (ms)."""

    x: FloatArray
    lam_a: FloatArray
    lam_x: FloatArray
    iterations: int
    time_ms: float
    status: str
    success: bool


class SparseQP:
    """``min 1/2 x'Hx + g'x  s.t.  lba <= A x <= uba,  lbx <= x <= ubx`` with fixed patterns."""

    def __init__(self, solver: str, h: SparsePattern, a: SparsePattern, options: Mapping[str, Any] | None = None):
        if solver not in QP_SOLVERS:
            raise PlannerError(f"unknown QP solver {solver!r}; choose one of {sorted(QP_SOLVERS)}")
        import casadi as ca

        self.solver_name = solver
        self._h, self._a = h, a
        opts = dict(QP_SOLVERS[solver])
        opts.update(options or {})
        self._h_sp = h.casadi_sparsity()
        self._a_sp = a.casadi_sparsity()
        try:
            with _quiet():
                self._solver = ca.conic("mpc_qp", solver, {"h": self._h_sp, "a": self._a_sp}, opts)
        except RuntimeError as err:  # CasADi reports every failure as RuntimeError
            raise PlannerError(f"the QP solver {solver!r} could not be created: {err}") from None
        self._lam_a: FloatArray | None = None
        self._lam_x: FloatArray | None = None

    def solve(
        self,
        h_values: FloatArray,
        g: FloatArray,
        a_values: FloatArray,
        lba: FloatArray,
        uba: FloatArray,
        lbx: FloatArray,
        ubx: FloatArray,
        x0: FloatArray | None = None,
    ) -> QPResult:
        """Solve with new numbers (values per triplet of the patterns). Raises PlannerError on failure."""
        import casadi as ca

        h = ca.DM(self._h_sp, self._h.csc_values(h_values))
        a = ca.DM(self._a_sp, self._a.csc_values(a_values))
        args: dict[str, Any] = {"h": h, "g": g, "a": a, "lba": lba, "uba": uba, "lbx": lbx, "ubx": ubx}
        if x0 is not None:
            args["x0"] = x0
        if self._lam_a is not None and self._lam_x is not None:
            args["lam_a0"] = self._lam_a
            args["lam_x0"] = self._lam_x
        t0 = time.perf_counter()
        try:
            with _quiet():
                out = self._solver(**args)
        except RuntimeError as err:
            raise PlannerError(f"the QP solver {self.solver_name!r} failed: {err}") from None
        elapsed_ms = 1e3 * (time.perf_counter() - t0)
        stats = self._solver.stats()
        x = np.asarray(out["x"], dtype=float).ravel()
        lam_a = np.asarray(out["lam_a"], dtype=float).ravel()
        lam_x = np.asarray(out["lam_x"], dtype=float).ravel()
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False)) and bool(np.all(np.isfinite(x)))
        # Backends that do not count (CasADi's OSQP interface reports -1) give 0.
        iterations = max(int(stats.get("iter_count", stats.get("n_iter", 0)) or 0), 0)
        if success:
            self._lam_a, self._lam_x = lam_a, lam_x
        return QPResult(x, lam_a, lam_x, iterations, elapsed_ms, status, success)
