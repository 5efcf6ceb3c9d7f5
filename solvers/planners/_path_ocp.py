"""The spatial economic MPC problem of Rocha et al., eq. (9), transcribed for CasADi.

Direct multiple shooting on ``N`` intervals of ``ds`` (m) with one explicit RK4 step each
(the paper uses an implicit RK4 in acados). Decision variables are ordered stage by stage,
``[xi_0, u_0, z_0, xi_1, u_1, z_1, ..., xi_N]``, with ``z_k = [zeta_long, zeta_lat, zeta_d]`` the
slacks of stage k, and constraints likewise ``[gap_k, path_k]``: the layout fatrop's structure
detection and the stage-wise warm-start shift need.

Stage cost (weights scaled as in Sec. III-B; ``~q`` are the dimensionless tuning weights)::

    ~q_d d^2 / d_max^2 + ~q_v (v_x - v_ref)^2 / dv_max^2 + ~q_sr delta_dot^2 / delta_dot_max^2
    + ~q_tr T_dot^2 / T_dot_max^2 + ~q_ax a_x^2 / a_x,max^2 + ~q_e E / (v_ref C_E T_max)
    + w2 |z|^2 + w1 sum(z)

with ``E = (P + P_aux) ds / s_dot`` the battery energy of the interval (J, eq. 2-3) and
``q_e = ~q_e / (v_ref C_E T_max)`` as the paper writes it (energy over the largest traction power
at the reference speed; the term carries seconds, so its weight relative to the others depends on
``ds``: the paper's ``ds = 1 m`` is the default here).

Terminal cost: the tracking terms at ``xi_N`` minus a kinetic-energy credit
``~q_e c K(xi_N) / (v_ref,N C_E T_max)`` with ``K = m (v_x^2 + v_y^2) / 2 + I_z r^2 / 2``. With
``c = 1`` the energy the horizon spends on speed it still has at its end is given back, so the
economic term prices what is dissipated (drag, rolling, slips, electric losses, auxiliaries) and
not the kinetic energy carried past the horizon; without it the controller sheds speed near
the horizon end to "save" energy it will have to spend again (the issue's trial).

Path constraints per stage (softened by the slacks, all in their own units):
``a_min <= v_x dv_x/ds <= a_max`` (the longitudinal acceleration as the evaluation model measures
it, bounds from the paper's 3 m/s^2 and the comfort limits), ``|a_y| <= a_y,max``,
``|d| <= d_bound``. Boxes: ``delta``, ``T``, the two rates, ``v_min <= v_x <= v_limit`` (hard: the
route's limit is not negotiable), ``xi_0`` fixed to the measured state.

Solvers: ``ipopt`` and ``fatrop`` through ``nlpsol`` (exact Hessian, solved to convergence every
step); ``sqp_rti`` is our own real-time iteration (:class:`_RtiStep`): the gradient, constraints
and their Jacobian from one CasADi function, the Hessian assembled stage block by stage block
(cost-only or exact Lagrangian, eigenvalues clipped), one QP with HPIPM (given the stage
structure) or qrqp, the full step. CasADi's ``sqpmethod`` with ``max_iter = 1`` was tried first:
when its QP or line search failed it returned the stale initial guess with a "maximum
iterations" status, which the closed loop could not tell from a good step.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np
import numpy.typing as npt

from solvers.errors import PlannerError
from solvers.planners._bicycle import N_SPATIAL_STATES, BicycleParams, power_terms, rk4_spatial, spatial_dynamics

__all__ = ["NU", "NZ", "OcpSettings", "OcpSolution", "PathOcp", "SolverName"]

FloatArray = npt.NDArray[np.float64]
SolverName = Literal["sqp_rti", "ipopt", "fatrop"]
NX = N_SPATIAL_STATES
NU = 2  # delta_dot, T_dot
NZ = 3  # slacks: longitudinal accel, lateral accel, track
NG_PATH = 6  # two sides of each softened constraint
_BIG = 1e6  # "no bound" for CasADi boxes


@dataclass(frozen=True, slots=True)
class OcpSettings:
    """Everything that fixes the NLP's structure and weights (SI units; ``q_*`` dimensionless)."""

    nodes: int
    ds_m: float
    q_d: float
    q_v: float
    q_steer_rate: float
    q_torque_rate: float
    q_ax: float
    q_e: float
    lateral_scale_m: float
    speed_error_scale_mps: float
    max_steer_rad: float
    max_steer_rate_radps: float
    max_torque_rate_nmps: float
    min_torque_nm: float
    max_torque_nm: float
    min_speed_mps: float
    max_long_accel_mps2: float
    max_long_decel_mps2: float
    max_lateral_accel_mps2: float
    auxiliary_power_w: float
    terminal_kinetic_credit: float
    slack_weight_quadratic: float
    slack_weight_linear: float
    solver: SolverName
    qp_solver: Literal["qrqp", "hpipm"]
    sqp_iterations: int
    max_iterations: int
    hessian: Literal["exact", "cost"] = "cost"


@dataclass(frozen=True, slots=True)
class OcpSolution:
    """One solve: states ``(N+1, 7)``, inputs ``(N, 2)``, slacks ``(N, 3)``, wall and CPU time (ms),
    success, iterations and the backend's status string."""

    xi: FloatArray
    u: FloatArray
    slack: FloatArray
    solve_time_ms: float
    cpu_time_ms: float
    success: bool
    iterations: int
    return_status: str


class PathOcp:
    """The NLP of eq. (9) with one CasADi solver, warm-started from the previous solution (shifted)."""

    def __init__(self, params: BicycleParams, settings: OcpSettings) -> None:
        self.params = params
        self.settings = settings
        n = settings.nodes
        self._stage = NX + NU + NZ
        self._nw = n * self._stage + NX
        self._ng = n * (NX + NG_PATH)
        try:
            self._build()
        except RuntimeError as err:  # CasADi reports a solver it cannot set up as RuntimeError
            raise PlannerError(f"the {settings.solver} solver could not be set up: {err}") from err
        self._w0: FloatArray | None = None
        self._lam_x0: FloatArray | None = None
        self._lam_g0: FloatArray | None = None

    # --- construction ----------------------------------------------------------------------

    def _build(self) -> None:
        st, p = self.settings, self.params
        n, ds = st.nodes, st.ds_m
        w = ca.SX.sym("w", self._nw)
        kappa = ca.SX.sym("kappa", n)
        v_ref = ca.SX.sym("v_ref", n + 1)
        d_bound = ca.SX.sym("d_bound", n)
        params = ca.vertcat(kappa, v_ref, d_bound)
        force_scale = p.motor_speed_per_wheel_speed_1pm * st.max_torque_nm  # C_E T_max (N)
        q_d = st.q_d / st.lateral_scale_m**2
        q_v = st.q_v / st.speed_error_scale_mps**2
        q_sr = st.q_steer_rate / st.max_steer_rate_radps**2
        q_tr = st.q_torque_rate / st.max_torque_rate_nmps**2
        q_ax = st.q_ax / st.max_long_accel_mps2**2
        q_e = st.q_e / force_scale  # over v_ref,i per node (eq. 9 scaling)
        # One stage's cost and constraints as a function of its own variables, built once and
        # called N times (it also gives the stage Hessian blocks of the RTI).
        zs, xn_s = ca.SX.sym("stage", self._stage), ca.SX.sym("xi_next", NX)
        k_s, vr_s, db_s = ca.SX.sym("kappa"), ca.SX.sym("v_ref"), ca.SX.sym("d_bound")
        xi, u, z = zs[:NX], zs[NX : NX + NU], zs[NX + NU :]
        pw = power_terms(p, xi, k_s)
        dxi_ds = spatial_dynamics(p, xi, u, k_s)
        a_l = xi[2] * dxi_ds[2]  # v_x dv_x/ds: what the evaluation model calls acceleration
        energy = (pw.mechanical_w + pw.electric_loss_w + st.auxiliary_power_w) * ds / pw.s_dot
        stage_cost = (
            q_d * xi[0] ** 2 + q_v * (xi[2] - vr_s) ** 2 + q_sr * u[0] ** 2 + q_tr * u[1] ** 2
            + q_ax * pw.accel_x**2 + q_e / vr_s * energy
            + st.slack_weight_quadratic * ca.sumsqr(z) + st.slack_weight_linear * ca.sum1(z)
        )
        stage_con = ca.vertcat(
            xn_s - rk4_spatial(p, xi, u, k_s, ds),
            a_l - z[0],  # <= a_max
            a_l + z[0],  # >= -a_min
            pw.accel_y - z[1],
            pw.accel_y + z[1],
            xi[0] - z[2] - db_s,  # <= 0
            xi[0] + z[2] + db_s,  # >= 0
        )
        f_stage = ca.Function("stage", [zs, xn_s, k_s, vr_s, db_s], [stage_cost, stage_con])
        lam_s = ca.SX.sym("lam", NX + NG_PATH)
        lagrangian = stage_cost if st.hessian == "cost" else stage_cost + ca.dot(lam_s, stage_con)
        hess_stage = ca.hessian(lagrangian, zs)[0]
        self.stage_hessian = ca.Function("stage_hess", [zs, xn_s, k_s, vr_s, db_s, lam_s], [hess_stage]).map(n)
        xt, vt = ca.SX.sym("xi_N", NX), ca.SX.sym("v_ref_N")
        kinetic = 0.5 * p.mass_kg * (xt[2] ** 2 + xt[3] ** 2) + 0.5 * p.yaw_inertia_kgm2 * xt[4] ** 2
        # Terminal cost: tracking minus the kinetic-energy credit (module docstring).
        term = q_d * xt[0] ** 2 + q_v * (xt[2] - vt) ** 2 - q_e / vt * st.terminal_kinetic_credit * kinetic
        f_term = ca.Function("terminal", [xt, vt], [term])
        self.terminal_hessian = ca.Function("terminal_hess", [xt, vt], [ca.hessian(term, xt)[0]])
        cost = ca.SX(0)
        g = []
        for k in range(n):
            base = k * self._stage
            c_k, g_k = f_stage(w[base : base + self._stage], w[base + self._stage : base + self._stage + NX],
                               kappa[k], v_ref[k], d_bound[k])
            cost += c_k
            g.append(g_k)
        cost += f_term(w[n * self._stage :], v_ref[n])
        nlp = {"x": w, "p": params, "f": cost, "g": ca.vertcat(*g)}
        self._lbg, self._ubg = self._constraint_bounds()
        self._solver = self._make_solver(nlp)

    def _constraint_bounds(self) -> tuple[FloatArray, FloatArray]:
        st = self.settings
        lb_path = [-_BIG, -st.max_long_decel_mps2, -_BIG, -st.max_lateral_accel_mps2, -_BIG, 0.0]
        ub_path = [st.max_long_accel_mps2, _BIG, st.max_lateral_accel_mps2, _BIG, 0.0, _BIG]
        lb = np.tile(np.concatenate([np.zeros(NX), lb_path]), st.nodes)
        ub = np.tile(np.concatenate([np.zeros(NX), ub_path]), st.nodes)
        return lb, ub

    def _make_solver(self, nlp: Mapping[str, Any]) -> Any:
        st = self.settings
        common: dict[str, Any] = {"print_time": False, "error_on_fail": False}
        if st.solver == "ipopt":
            opts = {
                **common,
                "ipopt": {
                    "print_level": 0,
                    "sb": "yes",
                    "max_iter": st.max_iterations,
                    "tol": 1e-6,
                    "warm_start_init_point": "yes",
                    "mu_init": 1e-3,
                },
            }
            return ca.nlpsol("ocp", "ipopt", nlp, opts)
        if st.solver == "fatrop":
            opts = {
                **common,
                "structure_detection": "auto",
                "equality": ([True] * NX + [False] * NG_PATH) * st.nodes,
                "fatrop": {"print_level": 0, "max_iter": st.max_iterations, "tol": 1e-6},
            }
            return ca.nlpsol("ocp", "fatrop", nlp, opts)
        return _RtiStep(nlp, st, self)

    # --- solving ---------------------------------------------------------------------------

    def initial_guess(self, xi0: FloatArray) -> None:
        """Seed the warm start with ``xi0`` held over the horizon (zero rates, zero slacks)."""
        stage = np.concatenate([xi0, np.zeros(NU + NZ)])
        self._w0 = np.concatenate([np.tile(stage, self.settings.nodes), xi0])
        self._lam_x0 = np.zeros(self._nw)
        self._lam_g0 = np.zeros(self._ng)

    def _shift(self, x: FloatArray, block: int) -> FloatArray:
        """Drop the first stage block and repeat the last one (the receding-horizon warm start)."""
        return np.concatenate([x[block:], x[-block:]]) if x.size > block else x

    def solve(
        self,
        xi0: FloatArray,
        kappa_1pm: FloatArray,
        v_ref_mps: FloatArray,
        v_max_mps: FloatArray,
        d_bound_m: FloatArray,
    ) -> OcpSolution:
        """Solve from the measured state ``xi0`` (7) with the horizon's curvature (N, 1/m), reference
        speeds (N+1, m/s), speed caps (N+1, m/s) and lateral bounds (N, m).

        CasADi failures are translated into :class:`PlannerError` here (the one boundary).
        """
        st = self.settings
        n = st.nodes
        if self._w0 is None:
            self.initial_guess(xi0)
        if self._w0 is None or self._lam_x0 is None or self._lam_g0 is None:
            raise RuntimeError("initial_guess did not set the warm start")
        lbx, ubx = self._variable_bounds(xi0, v_max_mps)
        w0 = np.clip(self._w0, lbx, ubx)
        w0[:NX] = xi0
        args = {
            "x0": w0,
            "lbx": lbx,
            "ubx": ubx,
            "lbg": self._lbg,
            "ubg": self._ubg,
            "p": np.concatenate([kappa_1pm, v_ref_mps, d_bound_m]),
        }
        if st.solver != "fatrop":
            args["lam_x0"] = self._lam_x0
            args["lam_g0"] = self._lam_g0
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            res = self._solver(**args)
        except RuntimeError as err:  # CasADi raises RuntimeError for backend failures
            raise PlannerError(f"the {st.solver} solver failed: {err}") from err
        elapsed_ms = (time.perf_counter() - t0) * 1e3
        cpu_ms = (time.thread_time() - c0) * 1e3
        stats = self._solver.stats()
        w = np.asarray(res["x"], dtype=float).ravel()
        finite = bool(np.all(np.isfinite(w)))
        status = str(stats.get("return_status", ""))
        iterations = int(stats.get("iter_count", st.sqp_iterations if st.solver == "sqp_rti" else 0))
        # A failed QP can leave a step far outside the boxes: that solution is not used. Interior
        # point QP solvers stop slightly outside active bounds; those solutions are clipped.
        gross = 1e-3 * (1 + np.abs(lbx)), 1e-3 * (1 + np.abs(ubx))
        finite = finite and bool(np.all(w >= lbx - gross[0]) and np.all(w <= ubx + gross[1]))
        if finite:
            w = np.clip(w, lbx, ubx)
        if st.solver == "sqp_rti":
            # One QP per step by design: success is the QP's, not the NLP's convergence.
            ok = finite and status == "Solve_Succeeded"
        else:
            ok = finite and bool(stats.get("success", False))
        if finite:
            self._w0 = self._shift(w, self._stage)
            self._lam_x0 = self._shift(np.asarray(res["lam_x"], dtype=float).ravel(), self._stage)
            self._lam_g0 = self._shift(np.asarray(res["lam_g"], dtype=float).ravel(), NX + NG_PATH)
        else:
            # Fall back on the previous plan, shifted: its first input is still a sensible one.
            w = np.clip(w0, lbx, ubx)
            self._w0 = self._shift(w, self._stage)
        xi = np.empty((n + 1, NX))
        u = np.empty((n, NU))
        z = np.empty((n, NZ))
        for k in range(n):
            b = k * self._stage
            xi[k], u[k], z[k] = w[b : b + NX], w[b + NX : b + NX + NU], w[b + NX + NU : b + self._stage]
        xi[n] = w[n * self._stage :]
        return OcpSolution(xi, u, z, elapsed_ms, cpu_ms, ok, iterations, status)

    def _variable_bounds(self, xi0: FloatArray, v_max_mps: FloatArray) -> tuple[FloatArray, FloatArray]:
        st = self.settings
        n = st.nodes
        lb_x = np.array([-_BIG, -1.0, st.min_speed_mps, -_BIG, -_BIG, -st.max_steer_rad, st.min_torque_nm])
        ub_x = np.array([_BIG, 1.0, _BIG, _BIG, _BIG, st.max_steer_rad, st.max_torque_nm])
        lb_u = np.array([-st.max_steer_rate_radps, -st.max_torque_rate_nmps, 0.0, 0.0, 0.0])
        ub_u = np.array([st.max_steer_rate_radps, st.max_torque_rate_nmps, _BIG, _BIG, _BIG])
        lb = np.concatenate([np.tile(np.concatenate([lb_x, lb_u]), n), lb_x])
        ub = np.concatenate([np.tile(np.concatenate([ub_x, ub_u]), n), ub_x])
        # Above a cap (the margin, or the plant drifting) the cap is lowered gradually, at half the
        # allowed deceleration, so that the QP stays feasible and pulls the speed back under it.
        v0 = float(xi0[2])
        for k in range(n + 1):
            reachable = math.sqrt(max(v0**2 - k * st.ds_m * st.max_long_decel_mps2, 0.0))
            ub[k * self._stage + 2] = max(float(v_max_mps[k]), st.min_speed_mps, reachable)
        lb[:NX] = ub[:NX] = xi0
        return lb, ub


class _RtiStep:
    """``sqp_iterations`` SQP iterations per call (1: real-time iteration): linearise at the warm
    start, solve one QP, take the full step (no line search). Called like a CasADi ``nlpsol``
    (``x0, lbx, ubx, lbg, ubg, p, lam_x0, lam_g0`` in; ``x, lam_x, lam_g`` out; :meth:`stats`).

    Hessian ``cost``: the cost's own Hessian (Gauss-Newton-like; the constraints' curvature is
    dropped); ``exact``: the Lagrangian's. Either is made positive semi-definite stage block by
    stage block by clipping eigenvalues at a small margin (the QP solvers need a convex QP).
    """

    def __init__(self, nlp: Mapping[str, Any], st: OcpSettings, ocp: PathOcp) -> None:
        w, params, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        jac = ca.jacobian(g, w)
        self._eval = ca.Function("rti_data", [w, params], [ca.gradient(f, w), g, jac])
        self._ocp = ocp
        stage = ocp._stage
        self._n, self._stage, self._nw = st.nodes, stage, w.shape[0]
        # Dense stage blocks: the convexified blocks may fill entries the Hessian had as zeros.
        blocks = [ca.Sparsity.dense(stage, stage)] * st.nodes + [ca.Sparsity.dense(NX, NX)]
        self._hess_sp, self._jac_sp = ca.diagcat(*blocks), jac.sparsity()
        qp_opts: dict[str, Any] = {"error_on_fail": False}
        if st.qp_solver == "qrqp":
            qp_opts.update({"print_iter": False, "print_header": False})
        else:
            n = st.nodes
            qp_opts.update(
                {
                    "N": n,
                    "nx": [NX] * (n + 1),
                    "nu": [NU + NZ] * n + [0],
                    "ng": [NG_PATH] * n + [0],
                    "hpipm": {"iter_max": 100, "warm_start": 0},
                }
            )
        self._qp = ca.conic("rti_qp", st.qp_solver, {"h": self._hess_sp, "a": self._jac_sp}, qp_opts)
        self._iterations = st.sqp_iterations
        self._stats: dict[str, Any] = {}

    def _hessian(self, w: FloatArray, p: FloatArray, lam_g: FloatArray) -> ca.DM:
        """Block-diagonal Hessian, each stage block's eigenvalues clipped at 1e-6."""
        n, stage = self._n, self._stage
        z = w[: n * stage].reshape(n, stage).T
        xn = w[stage : n * stage + NX]
        xn = np.stack([xn[k * stage : k * stage + NX] for k in range(n)], axis=1)
        kappa, v_ref, d_bound = p[:n], p[n : 2 * n + 1], p[2 * n + 1 :]
        lam = lam_g.reshape(n, NX + NG_PATH).T
        hs = np.asarray(self._ocp.stage_hessian(z, xn, kappa[None, :], v_ref[None, :n], d_bound[None, :], lam))
        hs = hs.reshape(stage, n, stage).transpose(1, 0, 2)
        ht = np.asarray(self._ocp.terminal_hessian(w[n * stage :], v_ref[n]))
        vals, vecs = np.linalg.eigh(0.5 * (hs + hs.transpose(0, 2, 1)))
        hs = np.einsum("kij,kj,klj->kil", vecs, np.maximum(vals, 1e-6), vecs)
        vt, qt = np.linalg.eigh(0.5 * (ht + ht.T))
        ht = (qt * np.maximum(vt, 1e-6)) @ qt.T
        # Column-major nonzeros of the block diagonal: each block's columns in turn.
        values = np.concatenate([hs.transpose(0, 2, 1).reshape(-1), ht.T.reshape(-1)])
        return ca.DM(self._hess_sp, values)

    def __call__(self, **args: Any) -> dict[str, Any]:
        w = np.asarray(args["x0"], dtype=float)
        p = np.asarray(args["p"], dtype=float)
        lam_g = np.asarray(args.get("lam_g0", np.zeros(self._jac_sp.size1())), dtype=float)
        lam_x = np.asarray(args.get("lam_x0", np.zeros(self._nw)), dtype=float)
        ok = True
        for _ in range(self._iterations):
            grad, g, jac = self._eval(w, p)
            gv = np.asarray(g).ravel()
            res = self._qp(
                h=self._hessian(w, p, lam_g), g=grad, a=jac,
                lba=args["lbg"] - gv, uba=args["ubg"] - gv, lbx=args["lbx"] - w, ubx=args["ubx"] - w,
            )
            ok = ok and bool(self._qp.stats().get("success", False))
            w = w + np.asarray(res["x"]).ravel()  # the full step: no line search in an RTI
            lam_g = np.asarray(res["lam_a"]).ravel()
            lam_x = np.asarray(res["lam_x"]).ravel()
        self._stats = {
            "return_status": "Solve_Succeeded" if ok else "QP_failed",
            "success": ok,
            "iter_count": self._iterations,
        }
        return {"x": w, "lam_x": lam_x, "lam_g": lam_g}

    def stats(self) -> dict[str, Any]:
        """Status of the last call: ``return_status``, ``success``, ``iter_count``."""
        return self._stats
