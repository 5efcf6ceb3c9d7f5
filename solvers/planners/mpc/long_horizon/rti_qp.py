"""The QP of one real-time iteration of the long-horizon MPC (eq. 41-43 linearised, eq. 60-67).

One fixed sparsity pattern per window size: the executed past is fixed by equal bounds, so the
same QP (and, for the persistent OSQP, the same solver set-up) serves every update. Variables per
interval ``i``: ``[E_i, a_i, j_i, b_i, F_i]`` (J, m/s^2, 1/s^2, N, N), then ``[E_n, a_n]``,
scaled for the solver. Rows: E and a dynamics (2n), the force definition (n), the hyperbolic
parts of the two force limits (2n).

On a route with traffic signals (``TimeWindows``) the time state ``t`` (Hamednia et al.) at each
signal's node is bounded to its chosen green window: one row per signal,
``t_sig = t_now + sum_i (dt_i(E_i, E_{i+1}) + dwell_i)`` over the intervals from the current node to
the signal, with ``dt_i = 2 ds_i / (v_i + v_{i+1})`` linearised at the linearisation point (exact
there). The time state is eliminated (its dynamics summed into the row): kept as variables with one
row per interval, OSQP needed 3 to 10 times more iterations (measured on the 5 km corridor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.planners.mpc.closed_loop import Solve
from solvers.planners.mpc.long_horizon.model import STARTUP_EPS, Model, Trajectory
from solvers.planners.mpc.qp import SparsePattern, SparseQP
from solvers.vehicle import GRAVITY_MPS2

__all__ = ["NV", "STARTUP_EPS", "V_CLAMP_MPS", "QPBuilder", "TimeWindows", "WindowSolution", "qp_size"]

FloatArray = npt.NDArray[np.float64]

NV = 5  # variables per interval: E, a, j, brake, F
V_CLAMP_MPS = 0.5  # speed below which derivatives of 1/v are taken at this value (stops, start)


def qp_size(n: int, timed: bool = False, signals: int = 0) -> tuple[int, int]:
    """Variables and rows of the QP of an ``n``-interval window (``timed``: with one time row for
    each of the route's ``signals``)."""
    return NV * n + 2, 5 * n + (signals if timed else 0)


@dataclass(frozen=True, slots=True, eq=False)
class TimeWindows:
    """Time constraints on grid nodes: node ``nodes[j]`` (global index) is crossed at a time in
    ``[lo_s[j], hi_s[j]]`` (s after departure)."""

    nodes: npt.NDArray[np.int64]
    lo_s: FloatArray
    hi_s: FloatArray


@dataclass(frozen=True, slots=True)
class WindowSolution:
    """The window's trajectory (None when the solve did not converge) and the solve's record."""

    trajectory: Trajectory | None
    solve: Solve


@dataclass(frozen=True, slots=True, eq=False)
class _Linearisation:
    """The window's numbers at the linearisation point that the cost and the rows share."""

    ds: FloatArray
    e_hat: FloatArray
    v_hat: FloatArray
    e_hat_mean: FloatArray
    v_hat_mean: FloatArray
    e_raw: FloatArray


class QPBuilder:
    """Fixed-pattern QP of one window of ``n`` intervals starting at grid interval ``w0``."""

    def __init__(self, model: Model, n: int, solver: str, windows: TimeWindows | None = None):
        self.model = model
        self.n = n
        self.windows = windows
        self.timed = windows is not None
        self.n_sig = 0 if windows is None else int(windows.nodes.size)
        nv, n_rows = qp_size(n, self.timed, self.n_sig)
        self.nv = nv
        i = np.arange(n)
        ie, ia, ij, ib, i_f = NV * i, NV * i + 1, NV * i + 2, NV * i + 3, NV * i + 4
        ie1, ia1 = NV * (i + 1), NV * (i + 1) + 1
        # Hessian pattern: the time term couples E_i, E_{i+1}; diagonal for a, j, F. E_i appears
        # twice on the diagonal (intervals i-1 and i): summed into one entry each.
        h_rows = np.concatenate([ie, ie1, ie, ie1, ia, ij, i_f])
        h_cols = np.concatenate([ie, ie1, ie1, ie, ia, ij, i_f])
        key = h_rows * nv + h_cols
        uniq, inv = np.unique(key, return_inverse=True)
        self._h_inv = inv
        self.h_pattern = SparsePattern.from_triplets(uniq // nv, uniq % nv, (nv, nv))
        r_dyn_e, r_dyn_a, r_force, r_hi, r_lo = i, n + i, 2 * n + i, 3 * n + i, 4 * n + i
        a_rows = np.concatenate([r_dyn_e, r_dyn_e, r_dyn_e, r_dyn_a, r_dyn_a, r_dyn_a,
                                 r_force, r_force, r_force, r_force, r_force,
                                 r_hi, r_hi, r_hi, r_lo, r_lo, r_lo])
        a_cols = np.concatenate([ie1, ie, ia, ia1, ia, ij,
                                 i_f, ib, ia, ie, ie1,
                                 i_f, ie, ie1, i_f, ie, ie1])
        if self.timed:  # row 5n + j: the time at signal j, over every node energy of the window
            nodes = NV * np.arange(n + 1)
            a_rows = np.concatenate([a_rows, np.repeat(5 * n + np.arange(self.n_sig), n + 1)])
            a_cols = np.concatenate([a_cols, np.tile(nodes, self.n_sig)])
        self.a_pattern = SparsePattern.from_triplets(a_rows, a_cols, (n_rows, nv))
        self.qp = SparseQP(solver, self.h_pattern, self.a_pattern)
        # Variable scaling: energies by a kinetic-energy scale, forces by m_eff * 1 m/s^2.
        g = model.grid
        v_ref = max(float(g.v_max_mps.max()), 1.0)
        e_ref = 0.5 * model.m_eff_kg * v_ref**2
        f_ref = model.m_eff_kg
        ds_ref = float(np.mean(g.ds_m))
        sc = np.empty(nv)
        sc[ie], sc[ia], sc[ij], sc[ib], sc[i_f] = e_ref, 1.0, 1.0 / ds_ref, f_ref, f_ref
        sc[NV * n], sc[NV * n + 1] = e_ref, 1.0
        self.scale = sc
        self.cost_scale = e_ref  # divide the objective by a kinetic-energy scale
        # The scalings of the solver's numbers, per Hessian and constraint entry (once, not per update).
        self._h_sc = sc[self.h_pattern.rows] * sc[self.h_pattern.cols] / e_ref
        self._a_sc = sc[self.a_pattern.cols]
        self._g_sc = sc / e_ref
        # Index arrays and constant pieces every update uses (made once, not per update).
        self._ie, self._ie1, self._ia, self._ij, self._ib, self._if = ie, ie1, ia, ij, ib, i_f
        self._e_nodes = NV * np.arange(n + 1)
        self._one, self._zeros = np.ones(n), np.zeros(n)
        self._inf = np.full(n, np.inf)
        self._bounds_w0: tuple[int, FloatArray, FloatArray] | None = None  # the static bounds of a window

    def _linearise(self, w0: int, lin: Trajectory) -> _Linearisation:
        m = self.model
        n = self.n
        e_hat = np.maximum(lin.e_j[w0 : w0 + n + 1], m.energy_j(np.array(V_CLAMP_MPS)))
        e_hat_mean = 0.5 * (e_hat[:-1] + e_hat[1:])
        return _Linearisation(m.grid.ds_m[w0 : w0 + n], e_hat, m.speed_mps(e_hat), e_hat_mean,
                              m.speed_mps(e_hat_mean), lin.e_j[w0 : w0 + n + 1])

    def _cost(self, p: _Linearisation, time_costate_w: float) -> tuple[FloatArray, FloatArray]:
        """Hessian values (per unique entry of the pattern) and the linear cost (J units)."""
        m = self.model
        mass, pw, ds = m.m_eff_kg, m.power, p.ds
        va, vb = p.v_hat[:-1], p.v_hat[1:]
        ssum = va + vb
        qa, qb = 1.0 / (mass * va), 1.0 / (mass * vb)
        c_t = (pw.p0_w + time_costate_w) * 2.0 * ds
        # d(dt)/dE and second derivatives of dt = 2 ds / (v_a + v_b).
        grad_a = -c_t * qa / ssum**2
        grad_b = -c_t * qb / ssum**2
        h_aa = c_t * (2 * qa**2 / ssum**3 + 1.0 / (mass**2 * va**3 * ssum**2))
        h_bb = c_t * (2 * qb**2 / ssum**3 + 1.0 / (mass**2 * vb**3 * ssum**2))
        h_ab = c_t * 2 * qa * qb / ssum**3
        # Hessian values per triplet (order of the pattern's triplets), summed into unique entries
        # (the unique keys are sorted, so their order matches the pattern).
        trip = np.concatenate([h_aa, h_bb, h_ab, h_ab, 2.0 * m.accel_weight * ds,
                               2.0 * m.jerk_weight * p.v_hat_mean * ds, 2.0 * pw.p3_per_n * ds])
        h_vals = np.bincount(self._h_inv, weights=trip, minlength=self.h_pattern.rows.size).astype(float)
        gvec = np.zeros(self.nv)
        ie, ie1 = self._ie, self._ie1
        # Linear part of the quadratic model: g = grad - H x_hat for the E terms of time; and
        # p1 v^3 dt = p1 (2 E_mean / m) ds. (Each index array holds distinct entries: no np.add.at.)
        p1 = pw.p1_w_per_mps3 * ds / mass
        gvec[ie] += grad_a - (h_aa * p.e_hat[:-1] + h_ab * p.e_hat[1:]) + p1
        gvec[ie1] += grad_b - (h_bb * p.e_hat[1:] + h_ab * p.e_hat[:-1]) + p1
        gvec[self._if] += pw.p2 * ds
        return h_vals, gvec

    def _rows(self, w0: int, p: _Linearisation) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Constraint values (per triplet) and row bounds: dynamics, force definition, force limits."""
        m = self.model
        n, mass, ds = self.n, m.m_eff_kg, p.ds
        g = m.grid
        c_e1 = 0.5 * m.f1_n_per_mps / (mass * np.maximum(p.v_hat_mean, V_CLAMP_MPS))  # f1 v linearised
        ce = m.f2_n_per_mps2 * 2.0 / mass * 0.5 + c_e1  # drag and f1 v per unit of each node's E
        sl = slice(w0, w0 + n)
        f_const = m.f0_n * g.cos_grade[sl] + m.mass_kg * GRAVITY_MPS2 * g.sin_grade[sl] + m.f1_n_per_mps * (
            p.v_hat_mean - 2 * c_e1 * p.e_hat_mean
        )
        # 1/v = sqrt(m / (2 E)) linearised at E_hat_mean (convex: the tangent lies below).
        inv_v = 1.0 / np.maximum(p.v_hat_mean, V_CLAMP_MPS)
        d_inv_v = -inv_v / (2.0 * np.maximum(p.e_hat_mean, m.energy_j(np.array(V_CLAMP_MPS))))
        inv_v0 = inv_v - d_inv_v * p.e_hat_mean  # intercept of the tangent
        hi, lo, mg = m.force_hi, m.force_lo, m.force_margin
        one = self._one
        a_vals = np.concatenate([
            one, -one, -mass * ds,  # E_{i+1} - E_i - m ds a_i = 0
            one, -one, -ds,  # a_{i+1} - a_i - ds j_i = 0
            one, -one, -mass * one, -ce, -ce,  # F - b - m a - c E_i - c E_{i+1} = f_const
            one, -0.5 * hi.c1_nmps * d_inv_v * mg, -0.5 * hi.c1_nmps * d_inv_v * mg,
            one, -0.5 * lo.c1_nmps * d_inv_v * mg, -0.5 * lo.c1_nmps * d_inv_v * mg,
        ])
        zeros, inf = self._zeros, self._inf
        lba = np.concatenate([zeros, zeros, f_const, -inf, (lo.c0_n + lo.c1_nmps * inv_v0) * mg])
        uba = np.concatenate([zeros, zeros, f_const, (hi.c0_n + hi.c1_nmps * inv_v0) * mg, inf])
        return a_vals, lba, uba

    def _time_rows(self, w0: int, p: _Linearisation, fix_upto: int, free_a0: bool,
                   time_now_s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The signal rows' values (per node energy of the window) and bounds: the linearised time
        from node ``fix_upto`` (the clock ``time_now_s``) to each signal ahead; ``dt`` exact at the
        linearisation point (its raw energies, a stop's 0 included), its slopes at the clamped
        speeds. A signal behind, outside the window, or at a node whose time the fixed past already
        decides (the next one, once its acceleration is fixed: planned by the update before) is free."""
        assert self.windows is not None
        m, n, ds, w = self.model, self.n, p.ds, self.windows
        va, vb = p.v_hat[:-1], p.v_hat[1:]
        ssum = va + vb
        d_a = -2.0 * ds / (ssum**2 * m.m_eff_kg * va)  # d dt_i / d E_i (s/J)
        d_b = -2.0 * ds / (ssum**2 * m.m_eff_kg * vb)  # d dt_i / d E_{i+1}
        v_raw = m.speed_mps(p.e_raw)
        dt = 2.0 * ds / np.maximum(v_raw[:-1] + v_raw[1:], 1e-9)
        k0 = max(fix_upto - w0, 0)  # intervals before the current node are driven: no terms
        const_i = dt - d_a * p.e_raw[:-1] - d_b * p.e_raw[1:] + m.grid.dwell_s[w0 : w0 + n]
        const_i[:k0] = 0.0
        d_a, d_b = d_a.copy(), d_b.copy()
        d_a[:k0] = d_b[:k0] = 0.0
        first = fix_upto + (1 if free_a0 else 2)
        vals = np.zeros((self.n_sig, n + 1))
        lo, hi = np.full(self.n_sig, -np.inf), np.full(self.n_sig, np.inf)
        cum_c = np.concatenate([[0.0], np.cumsum(const_i)])
        for j, node in enumerate(w.nodes):
            loc = int(node) - w0
            if node < first or loc > n:
                continue
            vals[j, :loc] += d_a[:loc]
            vals[j, 1 : loc + 1] += d_b[:loc]
            c = time_now_s + cum_c[loc]
            lo[j], hi[j] = w.lo_s[j] - c, w.hi_s[j] - c
        return vals.ravel(), lo, hi

    def _bounds(self, w0: int, p: _Linearisation, fix_upto: int, free_a0: bool,
                fixed_traj: Trajectory) -> tuple[FloatArray, FloatArray]:
        """Variable bounds: node speeds, comfort and jerk limits, force caps, the fixed past."""
        m = self.model
        if self._bounds_w0 is None or self._bounds_w0[0] != w0:
            self._bounds_w0 = (w0, *self._static_bounds(w0))
        lbx, ubx = self._bounds_w0[1].copy(), self._bounds_w0[2].copy()
        if m.max_jerk_mps3 is not None:
            # Time jerk = v * da/ds; bound with the linearisation speed and a small margin.
            jmax = 0.95 * m.max_jerk_mps3 / np.maximum(np.maximum(p.v_hat[:-1], p.v_hat[1:]), V_CLAMP_MPS)
            lbx[self._ij], ubx[self._ij] = -jmax, jmax
        # Nodes < fix_upto (global) and node fix_upto are the executed past: fixed; ``a`` at node
        # fix_upto too unless ``free_a0``.
        k_loc = fix_upto - w0
        if k_loc >= 0:
            idx_e = NV * np.arange(k_loc + 1)
            lbx[idx_e] = ubx[idx_e] = fixed_traj.e_j[w0 : fix_upto + 1]
            n_a = k_loc + (0 if free_a0 else 1)
            lbx[idx_e[:n_a] + 1] = ubx[idx_e[:n_a] + 1] = fixed_traj.a_mps2[w0 : fix_upto + 1][:n_a]
            if k_loc > 0:
                idx_j = NV * np.arange(k_loc) + 2
                lbx[idx_j] = ubx[idx_j] = fixed_traj.j_per_s2[w0:fix_upto]
        return lbx, ubx

    def _static_bounds(self, w0: int) -> tuple[FloatArray, FloatArray]:
        """The variable bounds of the window at ``w0`` that no update changes: node speeds, comfort
        limits, the brake's sign, the force caps."""
        m = self.model
        n, nv, g = self.n, self.nv, m.grid
        nodes = slice(w0, w0 + n + 1)
        lbx = np.full(nv, -np.inf)
        ubx = np.full(nv, np.inf)
        lbx[self._e_nodes] = m.energy_j(g.v_min_mps[nodes])
        ubx[self._e_nodes] = m.energy_j(g.v_max_mps[nodes])
        a_nodes = self._e_nodes + 1
        lbx[a_nodes], ubx[a_nodes] = -m.max_decel_mps2, m.max_accel_mps2
        lbx[self._ib], ubx[self._ib] = 0.0, np.inf
        lbx[self._if], ubx[self._if] = m.force_lo.cap_n * m.force_margin, m.force_hi.cap_n * m.force_margin
        return lbx, ubx

    def _x_hat(self, w0: int, lin: Trajectory) -> FloatArray:
        n = self.n
        sl = slice(w0, w0 + n)
        x_hat = np.zeros(self.nv)
        x_hat[self._ie], x_hat[self._ia], x_hat[self._ij] = lin.e_j[sl], lin.a_mps2[sl], lin.j_per_s2[sl]
        x_hat[self._ib], x_hat[self._if] = lin.brake_n[sl], lin.force_n[sl]
        x_hat[NV * n], x_hat[NV * n + 1] = lin.e_j[w0 + n], lin.a_mps2[w0 + n]
        return x_hat

    def solve(
        self, w0: int, lin: Trajectory, time_costate_w: float, fix_upto: int, free_a0: bool, fixed: Trajectory,
        start: Trajectory | None = None, eps: float | None = None, time_now_s: float = 0.0,
    ) -> WindowSolution:
        """One QP of the window ``[w0, w0 + n]`` linearised about ``lin``; nodes up to ``fix_upto``
        (global) keep the values of ``fixed`` (the executed past), ``a`` there too unless ``free_a0``.
        The solver starts from ``start`` (default ``lin``), with the duals of its last solve;
        ``eps``: a looser tolerance for this solve (the start-up's, :data:`STARTUP_EPS`);
        ``time_now_s``: the clock at node ``fix_upto`` (s; used with time windows)."""
        p = self._linearise(w0, lin)
        h, gvec = self._cost(p, time_costate_w)
        a, lba, uba = self._rows(w0, p)
        lbx, ubx = self._bounds(w0, p, fix_upto, free_a0, fixed)
        if self.timed:
            t_vals, t_lo, t_hi = self._time_rows(w0, p, fix_upto, free_a0, time_now_s)
            a, lba, uba = np.concatenate([a, t_vals]), np.concatenate([lba, t_lo]), np.concatenate([uba, t_hi])
        sc = self.scale
        lbx_s, ubx_s = lbx / sc, ubx / sc  # equal bounds stay equal: the executed past stays fixed
        res = self.qp.solve(
            h * self._h_sc, gvec * self._g_sc, a * self._a_sc,
            lba, uba, lbx_s, ubx_s, np.clip(self._x_hat(w0, start or lin) / sc, lbx_s, ubx_s), eps,
        )
        record = Solve(res.success, res.status, res.iterations, res.time_ms, res.cpu_time_ms)
        if not res.success:
            return WindowSolution(None, record)
        x = res.x * sc
        e = x[self._e_nodes]
        acc = x[self._e_nodes + 1]
        return WindowSolution(Trajectory(e, acc, x[self._ij], x[self._ib], x[self._if]), record)
