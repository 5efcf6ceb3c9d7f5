"""Sparse QPs for the MPC modes: CasADi's ``conic`` plugins, or OSQP kept set up between solves.

A :class:`SparseQP` is built once for a fixed sparsity pattern (Hessian and constraint matrix as
row/column triplets) and then solved many times with new numbers, which is what real-time
iterations need. Backend ``"osqp_persistent"`` drives the ``osqp`` package directly: it is set up
once (symbolic KKT factorisation, workspace) and each solve only updates the numbers and warm
starts, where CasADi's OSQP plugin builds a new OSQP workspace on every call (measured in
bench/bench_mpc_long_horizon.py). Every backend exception is translated here into
:class:`~solvers.errors.PlannerError` (the MPC's single error boundary); a solve that does not
converge is not an exception but a :class:`QPResult` with ``success = False``, which the closed
loop records and answers (``closed_loop.py``).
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

__all__ = ["PERSISTENT_OSQP", "QP_SOLVERS", "QPData", "QPResult", "SparsePattern", "SparseQP"]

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

# The osqp package driven directly (not through CasADi): set up once, numbers updated per solve.
PERSISTENT_OSQP = "osqp_persistent"
# Settings measured on the N = 400 long-horizon closed loop (bench/bench_mpc_long_horizon.py):
# no polishing (a second factorisation) and a termination check every 10 iterations keep every QP
# objective within 3e-6 (relative) of the eps = 1e-7 polished solution at a third of its time.
# Scaling: 10 Ruiz passes computed once, on the first solve's numbers (``equilibration_passes``,
# ours: OSQP rescales on every update, which made its own 10 passes cost 0.5 ms per update), and
# one pass of OSQP's own per update for what the numbers change. Against OSQP's 3 passes alone,
# the long-horizon start-up QPs on the EUDC need 5 to 20 times fewer iterations (13 s -> 1.5 s a
# request) and the 118 km closed loop's median update is 1.2 ms instead of 1.3.
_PERSISTENT_OSQP_SETTINGS: dict[str, Any] = {
    "verbose": False,
    "eps_abs": 1e-6,
    "eps_rel": 1e-6,
    "max_iter": 20000,
    "polishing": False,
    "equilibration_passes": 10,
    "scaling": 1,
    "check_termination": 10,
    "warm_starting": True,
}
QP_SOLVERS[PERSISTENT_OSQP] = _PERSISTENT_OSQP_SETTINGS


def _equilibration(
    hu: SparsePattern, ak: SparsePattern, hv: FloatArray, av: FloatArray, q: FloatArray, passes: int
) -> tuple[FloatArray, FloatArray, float]:
    """Ruiz equilibration of the KKT matrix ``[P A'; A 0]`` (``passes`` rounds of scaling every
    row and column by the square root of its largest entry), then a cost scale: variable scaling
    ``d``, row scaling ``e`` and ``c`` as OSQP computes them on setup (Stellato et al. 2020, Sec. 5.1),
    here once, from the first solve's numbers. Values given per triplet (``hu``: upper triangle)."""
    n, m = hu.shape[0], ak.shape[0]
    d, e = np.ones(n), np.ones(m)
    h, a = np.abs(hv), np.abs(av)
    for _ in range(passes):
        col = np.zeros(n)
        np.maximum.at(col, hu.cols, h)
        np.maximum.at(col, hu.rows, h)
        np.maximum.at(col, ak.cols, a)
        row = np.zeros(m)
        np.maximum.at(row, ak.rows, a)
        dd = 1.0 / np.sqrt(np.where(col > 1e-12, col, 1.0))
        ee = 1.0 / np.sqrt(np.where(row > 1e-12, row, 1.0))
        h = h * dd[hu.rows] * dd[hu.cols]
        a = a * ee[ak.rows] * dd[ak.cols]
        d, e = d * dd, e * ee
    col = np.zeros(n)
    np.maximum.at(col, hu.cols, h)
    np.maximum.at(col, hu.rows, h)
    scale = max(float(np.mean(col)), float(np.max(np.abs(q * d))), 1e-12)
    return d, e, 1.0 / scale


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
    """Solution ``x``, multipliers, iterations (as the backend counts them), wall and CPU time (ms)
    of the backend call (for the persistent OSQP: the number update and the solve)."""

    x: FloatArray
    lam_a: FloatArray
    lam_x: FloatArray
    iterations: int
    time_ms: float
    status: str
    success: bool
    cpu_time_ms: float = 0.0


@dataclass(frozen=True, slots=True, eq=False)
class QPData:
    """The numbers of one solve: Hessian and constraint values per triplet of the patterns, the
    linear cost, row bounds, variable bounds, an optional primal start and an optional tolerance
    (the persistent OSQP's ``eps_abs``/``eps_rel`` for this solve; the other backends keep theirs)."""

    h_values: FloatArray
    g: FloatArray
    a_values: FloatArray
    lba: FloatArray
    uba: FloatArray
    lbx: FloatArray
    ubx: FloatArray
    x0: FloatArray | None = None
    eps: float | None = None


class SparseQP:
    """``min 1/2 x'Hx + g'x  s.t.  lba <= A x <= uba,  lbx <= x <= ubx`` with fixed patterns."""

    def __init__(self, solver: str, h: SparsePattern, a: SparsePattern, options: Mapping[str, Any] | None = None):
        if solver not in QP_SOLVERS:
            raise PlannerError(f"unknown QP solver {solver!r}; choose one of {sorted(QP_SOLVERS)}")
        self.solver_name = solver
        opts = dict(QP_SOLVERS[solver])
        opts.update(options or {})
        self._backend: _PersistentOSQP | _CasadiConic = (
            _PersistentOSQP(h, a, opts) if solver == PERSISTENT_OSQP else _CasadiConic(solver, h, a, opts)
        )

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
        eps: float | None = None,
    ) -> QPResult:
        """Solve with new numbers (values per triplet of the patterns); a failed solve has
        ``success = False`` (the caller decides), a backend exception raises PlannerError.
        ``eps``: a tolerance for this solve only (the persistent OSQP), else the settings'."""
        return self._backend.solve(QPData(h_values, g, a_values, lba, uba, lbx, ubx, x0, eps))


class _CasadiConic:
    """A CasADi ``conic`` plugin, warm-started with the last successful solve's multipliers."""

    def __init__(self, solver: str, h: SparsePattern, a: SparsePattern, opts: Mapping[str, Any]):
        import casadi as ca

        self.solver_name = solver
        self._h, self._a = h, a
        self._h_sp = h.casadi_sparsity()
        self._a_sp = a.casadi_sparsity()
        self._lam_a: FloatArray | None = None
        self._lam_x: FloatArray | None = None
        try:
            with _quiet():
                self._solver = ca.conic("mpc_qp", solver, {"h": self._h_sp, "a": self._a_sp}, dict(opts))
        except RuntimeError as err:  # CasADi reports every failure as RuntimeError
            raise PlannerError(f"the QP solver {solver!r} could not be created: {err}") from None

    def solve(self, d: QPData) -> QPResult:
        import casadi as ca

        h = ca.DM(self._h_sp, self._h.csc_values(d.h_values))
        a = ca.DM(self._a_sp, self._a.csc_values(d.a_values))
        args: dict[str, Any] = {"h": h, "g": d.g, "a": a, "lba": d.lba, "uba": d.uba, "lbx": d.lbx, "ubx": d.ubx}
        if d.x0 is not None:
            args["x0"] = d.x0
        if self._lam_a is not None and self._lam_x is not None:
            args["lam_a0"] = self._lam_a
            args["lam_x0"] = self._lam_x
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            with _quiet():
                out = self._solver(**args)
        except RuntimeError as err:
            raise PlannerError(f"the QP solver {self.solver_name!r} failed: {err}") from None
        elapsed_ms = 1e3 * (time.perf_counter() - t0)
        cpu_ms = 1e3 * (time.process_time() - c0)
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
        return QPResult(x, lam_a, lam_x, iterations, elapsed_ms, status, success, cpu_ms)


class _PersistentOSQP:
    """The osqp package set up once for the patterns; each solve updates numbers and warm starts.

    OSQP has no separate variable bounds, so the constraint matrix is ``[A; I]`` with bounds
    ``[lba, lbx]..[uba, ubx]``; it wants the upper triangle of ``H``. Both stay in one CSC pattern
    for the solver's life (OSQP refactorises the KKT matrix numerically on each update, but keeps
    the symbolic factorisation and its workspace).
    """

    def __init__(self, h: SparsePattern, a: SparsePattern, settings: Mapping[str, Any]):
        import osqp
        import scipy.sparse as sp

        n = h.shape[0]
        if h.shape != (n, n) or a.shape[1] != n:
            raise PlannerError("internal error: QP pattern shapes do not match")
        self._n, self._m_a = n, a.shape[0]
        # Upper triangle of H (the patterns hold both triangles of the symmetric Hessian).
        upper = np.flatnonzero(h.rows <= h.cols)
        self._h_upper = upper
        self._h_rows = int(h.rows.size)
        hu = SparsePattern.from_triplets(h.rows[upper], h.cols[upper], (n, n))
        self._hu = hu
        # [A; I]: the identity rows carry the variable bounds.
        eye = np.arange(n, dtype=np.int64)
        ak = SparsePattern.from_triplets(
            np.concatenate([a.rows, self._m_a + eye]), np.concatenate([a.cols, eye]), (self._m_a + n, n)
        )
        self._ak = ak
        self._a_tail = np.ones(n)
        # Placeholder numbers for setup (all stored entries nonzero, H diagonally dominant): the
        # real numbers come with the first update, and OSQP rescales the data on every update.
        hu_vals = np.where(hu.rows == hu.cols, 1.0 + n, 1e-3)
        p_mat = sp.csc_matrix((hu.csc_values(hu_vals), hu.rows[hu.order], hu.colind), shape=(n, n))
        a_mat = sp.csc_matrix(
            (np.ones(ak.rows.size), ak.rows[ak.order], ak.colind), shape=(self._m_a + n, n)
        )
        self._solver = osqp.OSQP()
        self._equilibrate = int(dict(settings).pop("equilibration_passes", 0))
        settings = {k: v for k, v in settings.items() if k != "equilibration_passes"}
        self._d: FloatArray | None = None  # variable and row scaling of the first solve's data
        self._e: FloatArray | None = None
        self._c = 1.0
        self._h_scale: FloatArray | None = None
        self._a_scale: FloatArray | None = None
        self._q_scale: FloatArray | None = None
        self._eps = float(settings.get("eps_abs", 1e-3)), float(settings.get("eps_rel", 1e-3))
        self._eps_now = self._eps
        try:
            with _quiet():
                self._solver.setup(
                    p_mat, np.zeros(n), a_mat, np.full(self._m_a + n, -np.inf), np.full(self._m_a + n, np.inf),
                    **dict(settings),
                )
        except (ValueError, osqp.OSQPException) as err:
            raise PlannerError(f"the QP solver {PERSISTENT_OSQP!r} could not be set up: {err}") from None
        self._y: FloatArray | None = None

    def _csc_maps(self) -> None:
        """Index and scale maps from the caller's triplet values to the scaled CSC arrays."""
        assert self._h_scale is not None and self._a_scale is not None
        hu, ak = self._hu, self._ak
        self._px_src = self._h_upper[hu.order]
        self._px_scale = self._h_scale[hu.order]
        n_a = ak.rows.size - self._n
        src = ak.order
        from_a = src < n_a
        self._ax_pos = np.flatnonzero(from_a)
        self._ax_src = src[from_a]
        self._ax_scale = self._a_scale[src[from_a]]
        self._ax_const = np.where(from_a, 0.0, self._a_scale[src] * 1.0)

    def solve(self, d: QPData) -> QPResult:
        import osqp

        h_values, g, a_values, lba, uba, lbx, ubx, x0 = d.h_values, d.g, d.a_values, d.lba, d.uba, d.lbx, d.ubx, d.x0
        d_eps = d.eps
        # The osqp package does not check lengths on update (it would read past the arrays).
        n, m_a = self._n, self._m_a
        sizes = {"g": (len(g), n), "lbx": (len(lbx), n), "ubx": (len(ubx), n), "lba": (len(lba), m_a),
                 "uba": (len(uba), m_a), "h": (len(h_values), self._h_rows),
                 "a": (len(a_values), self._ak.rows.size - n)}
        if x0 is not None:
            sizes["x0"] = (len(x0), n)
        bad = [f"{k} has {got}, expected {want}" for k, (got, want) in sizes.items() if got != want]
        if bad:
            raise PlannerError(f"the QP solver {PERSISTENT_OSQP!r} failed: " + "; ".join(bad))
        t0, c0 = time.perf_counter(), time.process_time()
        q = np.asarray(g, dtype=float)
        lo = np.concatenate([lba, lbx])
        up = np.concatenate([uba, ubx])
        if self._equilibrate and self._d is None:
            hv = np.asarray(h_values, dtype=float)[self._h_upper]
            av = np.concatenate([np.asarray(a_values, dtype=float), self._a_tail])
            self._d, self._e, self._c = _equilibration(self._hu, self._ak, hv, av, q, self._equilibrate)
            hu, ak = self._hu, self._ak
            # The scaling per stored entry, once (fancy indexing on every update cost ~0.1 ms).
            self._h_scale = self._c * self._d[hu.rows] * self._d[hu.cols]
            self._a_scale = self._e[ak.rows] * self._d[ak.cols]
            self._q_scale = self._c * self._d
            self._csc_maps()
        col_s, row_s = self._d, self._e
        if col_s is not None and row_s is not None:
            # Straight into CSC order: the Hessian's upper entries from the caller's triplets, A's
            # from its values and the identity rows' constant scaled ones (the same numbers as
            # scaling per triplet and reordering, a third fewer array passes per update).
            px = np.asarray(h_values, dtype=float)[self._px_src] * self._px_scale
            ax = self._ax_const.copy()
            ax[self._ax_pos] = np.asarray(a_values, dtype=float)[self._ax_src] * self._ax_scale
            q, lo, up = q * self._q_scale, lo * row_s, up * row_s
        else:
            px = self._hu.csc_values(np.asarray(h_values, dtype=float)[self._h_upper])
            ax = self._ak.csc_values(np.concatenate([np.asarray(a_values, dtype=float), self._a_tail]))
        eps = self._eps if d_eps is None else (d_eps, d_eps)
        try:
            if eps != self._eps_now:
                self._solver.update_settings(eps_abs=eps[0], eps_rel=eps[1])
                self._eps_now = eps
            self._solver.update(q=q, l=lo, u=up, Px=px, Ax=ax)
            if x0 is not None:
                # The previous duals (kept inside OSQP) go with the caller's primal guess.
                x_start = np.asarray(x0, dtype=float) if col_s is None else np.asarray(x0, dtype=float) / col_s
                self._solver.warm_start(x=x_start, y=self._y)
            res = self._solver.solve(raise_error=False)
        except (ValueError, osqp.OSQPException) as err:
            raise PlannerError(f"the QP solver {PERSISTENT_OSQP!r} failed: {err}") from None
        status_val = int(res.info.status_val)
        x = np.array(res.x, dtype=float)
        y = np.array(res.y, dtype=float)
        if success_y := status_val == int(osqp.SolverStatus.OSQP_SOLVED):
            self._y = y.copy()  # in the solver's (equilibrated) units, as warm_start wants them
        if col_s is not None and row_s is not None:
            x, y = x * col_s, y * row_s / self._c
        elapsed_ms = 1e3 * (time.perf_counter() - t0)
        cpu_ms = 1e3 * (time.process_time() - c0)
        success = success_y and bool(np.all(np.isfinite(x)))
        # CasADi's sign convention for the multipliers (lam = y of OSQP): row and bound parts.
        return QPResult(
            x, y[: self._m_a], y[self._m_a :], int(res.info.iter), elapsed_ms, str(res.info.status), success, cpu_ms
        )
