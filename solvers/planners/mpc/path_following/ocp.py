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
step); ``sqp_rti`` is our own real-time iteration (:class:`_RtiStep`): one stage function mapped
over the horizon gives every stage's cost gradient, constraints, Jacobian and Hessian block
(exact Lagrangian by default), compiled to C once per machine when a C compiler is available
(:func:`compile_function`); the blocks are convexified in scaled variables, the input steps
damped (Levenberg-Marquardt), one QP is solved with HPIPM (given the stage structure) or qrqp
and the full step taken. CasADi's ``sqpmethod`` with ``max_iter = 1`` was tried first: when its
QP or line search failed it returned the stale initial guess with a "maximum iterations" status,
which the closed loop could not tell from a good step.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import casadi as ca
import numpy as np
import numpy.typing as npt
import scipy.sparse

from solvers.errors import PlannerError
from solvers.planners.mpc.path_following.bicycle import (
    N_SPATIAL_STATES,
    BicycleParams,
    power_terms,
    rk4_spatial,
    spatial_dynamics,
)

__all__ = [
    "DEFAULT_CACHE_MAX_MB",
    "NU",
    "NZ",
    "CompiledFunction",
    "OcpSettings",
    "OcpSolution",
    "PathOcp",
    "SolverName",
    "cache_dir",
    "cache_max_bytes",
    "compile_function",
    "evict",
    "variable_scales",
    "verify_library",
]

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
    hessian: Literal["exact", "cost"] = "exact"
    codegen: Literal["auto", "off"] = "auto"
    rti_input_damping: float = 1.0
    rk4_steps: int = 1  # explicit RK4 steps per shooting interval


# Entries of the weight vector the stage and terminal functions take (scaled as in Sec. III-B):
# q_d, q_v, q_steer_rate, q_torque_rate, q_ax, q_e (over v_ref), slack quadratic, slack linear,
# auxiliary power (W), terminal kinetic credit.
N_WEIGHTS = 10


def stage_weights(st: OcpSettings, p: BicycleParams) -> FloatArray:
    """The weight vector of the stage functions (see ``N_WEIGHTS``) from the tilde weights."""
    force_scale = p.motor_speed_per_wheel_speed_1pm * st.max_torque_nm  # C_E T_max (N)
    return np.array(
        [
            st.q_d / st.lateral_scale_m**2,
            st.q_v / st.speed_error_scale_mps**2,
            st.q_steer_rate / st.max_steer_rate_radps**2,
            st.q_torque_rate / st.max_torque_rate_nmps**2,
            st.q_ax / st.max_long_accel_mps2**2,
            st.q_e / force_scale,  # over v_ref,i per node (eq. 9 scaling)
            st.slack_weight_quadratic,
            st.slack_weight_linear,
            st.auxiliary_power_w,
            st.terminal_kinetic_credit,
        ],
        dtype=float,
    )


@dataclass(frozen=True, slots=True)
class CompiledFunction:
    """A CasADi function compiled to C and loaded: the function, its shared library and the
    seconds spent compiling it in this process (0 when it came from the cache)."""

    function: ca.Function
    library: str
    compile_s: float


def cache_dir() -> Path:
    """Where compiled functions are kept: ``$ECOPLAN_CASADI_CACHE`` or ``~/.cache/ecoplan/casadi``."""
    env = os.environ.get("ECOPLAN_CASADI_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "ecoplan" / "casadi"


DEFAULT_CACHE_MAX_MB = 256.0  # a stage function is 0.5-2 MB; the plant's about 0.2 MB
_STALE_TMP_S = 3600.0  # a compile's temporary folder older than this was left by a killed process


def cache_max_bytes() -> int:
    """The cache's size cap (bytes): ``$ECOPLAN_CASADI_CACHE_MAX_MB`` (MB, > 0) or 256 MB."""
    raw = os.environ.get("ECOPLAN_CASADI_CACHE_MAX_MB")
    if raw is None:
        return int(DEFAULT_CACHE_MAX_MB * 2**20)
    try:
        mb = float(raw)
    except ValueError:
        mb = math.nan
    if not (math.isfinite(mb) and mb > 0):
        raise PlannerError(f"ECOPLAN_CASADI_CACHE_MAX_MB must be a number of MB > 0; got {raw!r}")
    return int(mb * 2**20)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _safe_owned(path: Path) -> str | None:
    """Why ``path`` must not be trusted (not ours, or writable by group or others), or None."""
    st = path.lstat()
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"{path} is owned by uid {st.st_uid}, not by this process's {os.getuid()}"
    if st.st_mode & 0o022:
        return f"{path} is writable by its group or others (mode {st.st_mode & 0o777:o})"
    if path.is_symlink():
        return f"{path} is a symbolic link"
    return None


def verify_library(library: Path) -> str | None:
    """Why the cached ``library`` must not be loaded, or None when it may: it and its folder are
    owned by this user and not group- or world-writable, and its SHA-256 matches the digest
    written beside it (``<library>.sha256``) when it was compiled."""
    for path in (library.parent, library):
        why = _safe_owned(path)
        if why:
            return why
    digest = library.with_name(library.name + ".sha256")
    if not digest.exists():
        return f"{library} has no digest file"
    why = _safe_owned(digest)
    if why:
        return why
    if digest.read_text().strip() != _sha256(library):
        return f"{library} does not match its SHA-256 digest (changed since it was compiled)"
    return None


def evict(folder: Path, max_bytes: int, keep: Path | None = None) -> list[Path]:
    """Remove the least recently used libraries (by modification time, which a load refreshes) until
    the folder's libraries total at most ``max_bytes``; ``keep`` is never removed. Also removes
    compile folders left by killed processes. Returns the removed libraries."""
    now = time.time()
    for tmp in folder.glob("tmp*"):
        try:
            if tmp.is_dir() and now - tmp.stat().st_mtime > _STALE_TMP_S:
                shutil.rmtree(tmp, ignore_errors=True)
        except OSError:
            continue
    libs = []
    for lib in folder.glob("*.so"):
        try:
            st = lib.stat()
        except OSError:
            continue
        libs.append((st.st_mtime, st.st_size, lib))
    total = sum(size for _, size, _ in libs)
    removed = []
    for _, size, lib in sorted(libs, key=lambda t: t[0]):
        if total <= max_bytes:
            break
        if keep is not None and lib == keep:
            continue
        for path in (lib, lib.with_name(lib.name + ".sha256")):
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
        total -= size
        removed.append(lib)
    return removed


def _compile_into(fn: ca.Function, folder: Path, library: Path) -> bool:
    """Generate, compile and install ``library`` with its digest; False without a compiler or on failure."""
    compiler = shutil.which(os.environ.get("CC", "gcc"))
    if compiler is None:
        return False
    name = fn.name()
    try:
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            gen.add(fn)
            gen.generate(tmp + os.sep)
            built = Path(tmp) / f"{name}.so"
            subprocess.run([compiler, *_CFLAGS, str(Path(tmp) / f"{name}.c"), "-o", str(built), "-lm"],
                           check=True, capture_output=True, timeout=600)
            os.chmod(built, 0o755)
            digest = Path(tmp) / "digest"
            digest.write_text(_sha256(built))
            os.chmod(digest, 0o644)
            # Digest first, then the library, each atomic: a concurrent process sees all or nothing.
            os.replace(digest, library.with_name(library.name + ".sha256"))
            os.replace(built, library)
    except (OSError, subprocess.SubprocessError):
        return False
    return True


_CFLAGS = ("-O1", "-shared", "-fPIC")  # -O2 compiles 1.5x longer and runs no faster (measured)


def compile_function(fn: ca.Function) -> CompiledFunction | None:
    """``fn`` generated as C, compiled with the machine's C compiler (``$CC`` or gcc) and loaded.

    The library is cached under :func:`cache_dir`, named by a hash of the serialised function
    (which includes every constant baked into it, e.g. the vehicle's parameters) and the flags,
    so each distinct function compiles once per machine. What is loaded is checked first
    (:func:`verify_library`: owner, no group/world write permission, the SHA-256 digest written at
    compile time); a library that fails the check is compiled again in its place. The folder is
    created private (0700) and kept under :func:`cache_max_bytes` by evicting the least recently
    used libraries (:func:`evict`). Returns ``None`` (the caller keeps CasADi's virtual machine)
    when there is no compiler, the compile fails, or the folder itself is not safe to load from.
    """
    key = hashlib.sha256((fn.serialize() + " ".join(_CFLAGS)).encode()).hexdigest()[:20]
    name = fn.name()
    folder = cache_dir()
    library = folder / f"{name}_{key}.so"
    t0 = time.perf_counter()
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError:
        return None
    if _safe_owned(folder) is not None:
        return None  # someone else could swap what we load: no cache, no compiled code
    compiled_now = False
    if library.exists() and verify_library(library) is not None:
        for path in (library, library.with_name(library.name + ".sha256")):
            try:
                path.unlink()
            except OSError:
                return None
    if not library.exists():
        # Only a library missing from the cache needs the compiler (an image may ship the cache only).
        if not _compile_into(fn, folder, library):
            return None
        compiled_now = True
        evict(folder, cache_max_bytes(), keep=library)
    if verify_library(library) is not None:
        return None
    compile_s = time.perf_counter() - t0 if compiled_now else 0.0
    try:
        os.utime(library)  # recently used: the eviction keeps it longest
        loaded = ca.external(name, str(library))
    except (OSError, RuntimeError):
        return None
    return CompiledFunction(loaded, str(library), compile_s)


@dataclass(frozen=True, slots=True)
class OcpSolution:
    """One solve: states ``(N+1, 7)``, inputs ``(N, 2)``, slacks ``(N, 3)``, wall and CPU time (ms),
    success, iterations, the backend's status string, the largest change projecting the solution
    onto its boxes, whether the previous plan (shifted) stands in for a failed solve, and the QP
    solver's iterations (sqp_rti)."""

    xi: FloatArray
    u: FloatArray
    slack: FloatArray
    solve_time_ms: float
    cpu_time_ms: float
    success: bool
    iterations: int
    return_status: str
    projection: float = 0.0
    previous_plan: bool = False
    qp_iterations: int = 0  # sqp_rti: the QP solver's own iterations (HPIPM: interior-point), else 0


@dataclass(frozen=True, slots=True, eq=False)
class _StageFunctions:
    """The symbolic stage cost and constraints (inputs: stage variables, next state, curvature,
    reference speed, lateral bound, weights) and the terminal cost (final state, its reference
    speed, weights)."""

    stage_in: tuple[ca.SX, ...]
    cost: ca.SX
    con: ca.SX
    term_in: tuple[ca.SX, ...]
    term: ca.SX


class PathOcp:
    """The NLP of eq. (9) with one CasADi solver, warm-started from the previous solution (shifted)."""

    def __init__(self, params: BicycleParams, settings: OcpSettings) -> None:
        self.params = params
        self.settings = settings
        n = settings.nodes
        self._stage = NX + NU + NZ
        self._nw = n * self._stage + NX
        self._ng = n * (NX + NG_PATH)
        self.codegen: CompiledFunction | None = None
        try:
            self._build()
        except RuntimeError as err:  # CasADi reports a solver it cannot set up as RuntimeError
            raise PlannerError(f"the {settings.solver} solver could not be set up: {err}") from err
        self._lb_box, self._ub_box = self._box_bounds()
        self._speed_idx = np.arange(n + 1) * self._stage + 2  # v_x of every node in w
        self._braking_v2 = np.arange(n + 1) * settings.ds_m * settings.max_long_decel_mps2  # v^2 shed by node k
        self._w0: FloatArray | None = None
        self._lam_x0: FloatArray | None = None
        self._lam_g0: FloatArray | None = None

    # --- construction ----------------------------------------------------------------------

    def _stage_functions(self) -> _StageFunctions:
        """One stage's cost and constraints as a function of its own variables and the weights
        (symbolic, so that one compiled function serves every weighting), and the terminal cost."""
        st, p = self.settings, self.params
        ds = st.ds_m
        zs, xn_s = ca.SX.sym("stage", self._stage), ca.SX.sym("xi_next", NX)
        k_s, vr_s, db_s = ca.SX.sym("kappa"), ca.SX.sym("v_ref"), ca.SX.sym("d_bound")
        q = ca.SX.sym("q", N_WEIGHTS)
        xi, u, z = zs[:NX], zs[NX : NX + NU], zs[NX + NU :]
        pw = power_terms(p, xi, k_s)
        dxi_ds = spatial_dynamics(p, xi, u, k_s)
        a_l = xi[2] * dxi_ds[2]  # v_x dv_x/ds: what the evaluation model calls acceleration
        energy = (pw.mechanical_w + pw.electric_loss_w + q[8]) * ds / pw.s_dot
        stage_cost = (
            q[0] * xi[0] ** 2 + q[1] * (xi[2] - vr_s) ** 2 + q[2] * u[0] ** 2 + q[3] * u[1] ** 2
            + q[4] * pw.accel_x**2 + q[5] / vr_s * energy
            + q[6] * ca.sumsqr(z) + q[7] * ca.sum1(z)
        )
        stage_con = ca.vertcat(
            xn_s - rk4_spatial(p, xi, u, k_s, ds, st.rk4_steps),
            a_l - z[0],  # <= a_max
            a_l + z[0],  # >= -a_min
            pw.accel_y - z[1],
            pw.accel_y + z[1],
            xi[0] - z[2] - db_s,  # <= 0
            xi[0] + z[2] + db_s,  # >= 0
        )
        xt, vt = ca.SX.sym("xi_N", NX), ca.SX.sym("v_ref_N")
        kinetic = 0.5 * p.mass_kg * (xt[2] ** 2 + xt[3] ** 2) + 0.5 * p.yaw_inertia_kgm2 * xt[4] ** 2
        # Terminal cost: tracking minus the kinetic-energy credit (module docstring).
        term = q[0] * xt[0] ** 2 + q[1] * (xt[2] - vt) ** 2 - q[5] / vt * q[9] * kinetic
        return _StageFunctions((zs, xn_s, k_s, vr_s, db_s, q), stage_cost, stage_con, (xt, vt, q), term)

    def _build(self) -> None:
        st = self.settings
        self.weights = stage_weights(st, self.params)
        f = self._stage_functions()
        self._lbg, self._ubg = self._constraint_bounds()
        if st.solver == "sqp_rti":
            self._build_rti(f)
            return
        self.codegen = None
        n = st.nodes
        w = ca.SX.sym("w", self._nw)
        kappa, v_ref, d_bound = ca.SX.sym("kappa", n), ca.SX.sym("v_ref", n + 1), ca.SX.sym("d_bound", n)
        f_stage = ca.Function("stage", list(f.stage_in), [f.cost, f.con])
        f_term = ca.Function("terminal", list(f.term_in), [f.term])
        qn = self.weights
        cost = ca.SX(0)
        g = []
        for k in range(n):
            base = k * self._stage
            c_k, g_k = f_stage(w[base : base + self._stage], w[base + self._stage : base + self._stage + NX],
                               kappa[k], v_ref[k], d_bound[k], qn)
            cost += c_k
            g.append(g_k)
        cost += f_term(w[n * self._stage :], v_ref[n], qn)
        nlp = {"x": w, "p": ca.vertcat(kappa, v_ref, d_bound), "f": cost, "g": ca.vertcat(*g)}
        self._solver = self._make_solver(nlp)

    def _build_rti(self, f: _StageFunctions) -> None:
        """The stage data the RTI needs (gradient, constraints, Jacobian, Hessian of one stage),
        compiled when it can be, mapped over the horizon; the terminal cost's gradient and Hessian."""
        st = self.settings
        zs = f.stage_in[0]
        lam_s = ca.SX.sym("lam", NX + NG_PATH)
        lagrangian = f.cost if st.hessian == "cost" else f.cost + ca.dot(lam_s, f.con)
        stage_data = ca.Function(
            "path_ocp_stage",
            [*f.stage_in, lam_s],
            [ca.densify(ca.gradient(f.cost, zs)), ca.densify(f.con), ca.densify(ca.jacobian(f.con, zs)),
             ca.densify(ca.hessian(lagrangian, zs)[0])],
        )
        self.jacobian_pattern = ca.jacobian(f.con, zs).sparsity()
        self.codegen = compile_function(stage_data) if st.codegen == "auto" else None
        self.stage_data = (self.codegen.function if self.codegen else stage_data).map(st.nodes)
        xt = f.term_in[0]
        self.terminal_data = ca.Function("terminal_data", list(f.term_in),
                                         [ca.gradient(f.term, xt), ca.densify(ca.hessian(f.term, xt)[0])])
        self._solver = self._make_solver({})  # the RTI works on the stage functions, not an NLP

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
        return _RtiStep(st, self)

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

        A converged solution (projected onto its boxes: interior-point QP solvers stop slightly
        outside active bounds; ``projection`` is the largest change) becomes the next warm start,
        shifted. A solve that does not converge is not used: the solution returned is the previous
        plan, shifted (``success`` False, ``previous_plan`` True), whose first input is the one the
        last converged plan had for this step. CasADi failures are translated into
        :class:`PlannerError` here (the one boundary).
        """
        st = self.settings
        if self._w0 is None:
            self.initial_guess(xi0)
        if self._w0 is None or self._lam_x0 is None or self._lam_g0 is None:
            raise RuntimeError("initial_guess did not set the warm start")
        lbx, ubx = self._variable_bounds(xi0, v_max_mps)
        w0 = np.minimum(np.maximum(self._w0, lbx), ubx)
        w0[:NX] = xi0
        args = {"x0": w0, "lbx": lbx, "ubx": ubx, "lbg": self._lbg, "ubg": self._ubg,
                "p": np.concatenate([kappa_1pm, v_ref_mps, d_bound_m])}
        if st.solver != "fatrop":
            args["lam_x0"] = self._lam_x0
            args["lam_g0"] = self._lam_g0
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            res = self._solver(**args)
        except RuntimeError as err:  # CasADi raises RuntimeError for backend failures
            raise PlannerError(f"the {st.solver} solver failed: {err}") from err
        elapsed_ms, cpu_ms = (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3
        stats = self._solver.stats()
        status = str(stats.get("return_status", ""))
        iterations = int(stats.get("iter_count", st.sqp_iterations if st.solver == "sqp_rti" else 0))
        w = np.asarray(res["x"], dtype=float).ravel()
        ok, projection = self._accept(w, lbx, ubx, status, bool(stats.get("success", False)))
        if ok:
            w_used = np.minimum(np.maximum(w, lbx), ubx)
            self._w0 = self._shift(w_used, self._stage)
            self._lam_x0 = self._shift(np.asarray(res["lam_x"], dtype=float).ravel(), self._stage)
            self._lam_g0 = self._shift(np.asarray(res["lam_g"], dtype=float).ravel(), NX + NG_PATH)
        else:
            w_used = w0  # the previous plan, shifted (the warm start)
            self._w0 = self._shift(w0, self._stage)
        xi, u, z = self._unpack(w_used)
        return OcpSolution(xi, u, z, elapsed_ms, cpu_ms, ok, iterations, status, projection, not ok,
                           int(stats.get("qp_iter_count", 0)))

    def _accept(self, w: FloatArray, lbx: FloatArray, ubx: FloatArray, status: str,
                converged: bool) -> tuple[bool, float]:
        """Whether a solution is used, and how far projecting it onto its boxes moves it. A failed
        QP can leave a step far outside the boxes (beyond 1e-3 of their size): that one is not."""
        if not bool(np.all(np.isfinite(w))):
            return False, math.inf
        projected = np.minimum(np.maximum(w, lbx), ubx)
        moved = np.abs(projected - w)
        inside = bool(np.all(moved <= 1e-3 * (1 + np.abs(np.where(w < lbx, lbx, ubx)))))
        projection = float(np.max(moved)) if w.size else 0.0
        # sqp_rti: one QP per step by design: success is the QP's, not the NLP's convergence.
        ok = status in RTI_ACCEPTED if self.settings.solver == "sqp_rti" else converged
        return inside and ok, projection

    def _unpack(self, w: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        n, stage = self.settings.nodes, self._stage
        stages = w[: n * stage].reshape(n, stage)
        xi = np.concatenate([stages[:, :NX], w[None, n * stage :]])
        return xi, stages[:, NX : NX + NU].copy(), stages[:, NX + NU :].copy()

    def _box_bounds(self) -> tuple[FloatArray, FloatArray]:
        """The variable bounds that do not change between solves."""
        st = self.settings
        n = st.nodes
        lb_x = np.array([-_BIG, -1.0, st.min_speed_mps, -_BIG, -_BIG, -st.max_steer_rad, st.min_torque_nm])
        ub_x = np.array([_BIG, 1.0, _BIG, _BIG, _BIG, st.max_steer_rad, st.max_torque_nm])
        lb_u = np.array([-st.max_steer_rate_radps, -st.max_torque_rate_nmps, 0.0, 0.0, 0.0])
        ub_u = np.array([st.max_steer_rate_radps, st.max_torque_rate_nmps, _BIG, _BIG, _BIG])
        lb = np.concatenate([np.tile(np.concatenate([lb_x, lb_u]), n), lb_x])
        ub = np.concatenate([np.tile(np.concatenate([ub_x, ub_u]), n), ub_x])
        return lb, ub

    def _variable_bounds(self, xi0: FloatArray, v_max_mps: FloatArray) -> tuple[FloatArray, FloatArray]:
        st = self.settings
        lb, ub = self._lb_box.copy(), self._ub_box.copy()
        # Above a cap (the margin, or the plant drifting) the cap is lowered gradually, at half the
        # allowed deceleration, so that the QP stays feasible and pulls the speed back under it.
        reachable = np.sqrt(np.maximum(float(xi0[2]) ** 2 - self._braking_v2, 0.0))
        ub[self._speed_idx] = np.maximum(np.maximum(v_max_mps, st.min_speed_mps), reachable)
        lb[:NX] = ub[:NX] = xi0
        return lb, ub


# Smallest eigenvalue of a stage Hessian block in scaled variables (each variable over its
# natural range, :func:`variable_scales`): the cost is O(1) there, so this is a negligible
# proximal term in every direction alike.
_EIGEN_FLOOR = 1e-6
# Largest constraint violation of a QP step counted as solved (units of the constraints: m, rad,
# m/s, N m, m/s^2); HPIPM's own tolerances are far below it.
_QP_RESIDUAL_TOL = 1e-5


def variable_scales(st: OcpSettings) -> FloatArray:
    """Natural range of each stage variable ``[xi, u, z]`` (their units): the Sec. III-B scales
    where the paper gives them (d_max, (v_x - v_ref)_max, delta_max, the rate limits, T_max),
    0.1 rad for the heading error, 1 m/s for v_y, 0.5 rad/s for the yaw rate, 1 for the slacks."""
    xi = [st.lateral_scale_m, 0.1, st.speed_error_scale_mps, 1.0, 0.5, st.max_steer_rad, st.max_torque_nm]
    u = [st.max_steer_rate_radps, st.max_torque_rate_nmps]
    return np.array(xi + u + [1.0] * NZ, dtype=float)


def _convexify(h: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Symmetric blocks ``(K, m, m)`` with their eigenvalues raised to at least ``_EIGEN_FLOOR``."""
    vals, vecs = np.linalg.eigh(0.5 * (h + h.transpose(0, 2, 1)))
    return np.asarray((vecs * np.maximum(vals, _EIGEN_FLOOR)[:, None, :]) @ vecs.transpose(0, 2, 1), dtype=float)


def _bind(fn: ca.Function, inputs: list[FloatArray], outputs: list[FloatArray]) -> tuple[Any, Any]:
    """``fn``'s zero-copy buffer bound to ``inputs``/``outputs`` (contiguous float arrays, one per
    argument, of its nonzero counts); returns the buffer (kept alive, has ``stats()``) and ``eval()``."""
    pair: Any = fn.buffer()  # CasADi's stubs get the (buffer, eval) signatures wrong
    buf, evaluate = pair
    for i, arr in enumerate(inputs):
        buf.set_arg(i, arr.data)
    for i, arr in enumerate(outputs):
        buf.set_res(i, arr.data)
    return buf, evaluate


# HPIPM's interior-point iterations per QP: the scaled QPs of the Rocha laps take 8 on average and
# at most 11-12 (tight tracks included); the cap bounds the worst step at about twice the mean
# step time. A QP stopped there is used when its step satisfies the QP's constraints (an inexact
# step, as every RTI step is) and counted (``qp_iteration_limit_steps``); else the step failed.
QP_ITERATION_CAP = 20
RTI_ACCEPTED = ("Solve_Succeeded", "QP_iteration_limit")  # RTI statuses whose step is applied


def _qp_options(st: OcpSettings) -> dict[str, Any]:
    """Options of the RTI's QP solver: HPIPM gets the stage structure and the iteration cap."""
    opts: dict[str, Any] = {"error_on_fail": False}
    if st.qp_solver == "qrqp":
        opts.update({"print_iter": False, "print_header": False})
    else:
        opts.update({"N": st.nodes, "nx": [NX] * (st.nodes + 1), "nu": [NU + NZ] * st.nodes + [0],
                     "ng": [NG_PATH] * st.nodes + [0],
                     "hpipm": {"iter_max": QP_ITERATION_CAP, "warm_start": 0, "mode": "speed_abs"}})
    return opts


class _RtiStep:
    """``sqp_iterations`` SQP iterations per call (1: real-time iteration): linearise at the warm
    start, solve one QP, take the full step (no line search). Called like a CasADi ``nlpsol``
    (``x0, lbx, ubx, lbg, ubg, p, lam_x0, lam_g0`` in; ``x, lam_x, lam_g`` out; :meth:`stats`).

    Hessian ``exact`` (default): the Lagrangian's, so the curvature of the dynamics and of the
    softened acceleration limits is in the QP; ``cost``: the cost's own (Gauss-Newton-like). Each
    stage block is made positive definite (the QP solvers need a convex QP) by raising its
    eigenvalues to ``_EIGEN_FLOOR`` **in scaled variables** (:func:`variable_scales`), and a
    Levenberg-Marquardt term ``rti_input_damping`` (also scaled: ``mu (du / u_max)^2``) is added
    on the input steps. The damping changes the step, not the fixed point: a converged iterate
    solves the NLP as before.

    Why (the Table I lap ``{q_ax, q_e} = {0, 10}`` that left the track): the first version clipped
    the eigenvalues at 1e-6 *in SI units*. In the torque-rate direction that floor is
    1e-6 (N m/s)^-2 x (4000 N m/s)^2 = 16 in scaled units, against 0.1 from the rate weight itself
    (0.4 in torque): an accidental proximal term that let each RTI move the torque plan by about
    1 % of the way to the optimum (measured at a fixed state). With ``q_ax = 0`` nothing else
    curves the cost in torque, so the closed loop braked too late into the 30 m corner, ran up to
    6.5 m/s^2 of lateral acceleration, the steering rate flipped between its bounds, the QPs failed
    and the car left the road. With the floor scaled but no damping the steering jumps between
    steps instead (lateral acceleration up to 4.1 m/s^2); ``mu = 1`` on both inputs keeps the
    30 m corner within 3.1 m/s^2 (``tests/solvers/planners/test_path_rti.py``).

    The QP is posed **in the scaled variables** too (``dw = D dw_s`` with ``D`` the
    :func:`variable_scales`; constraint rows stay in their units): HPIPM's interior point is not
    scale invariant, and in SI units (torque in N m next to a heading error in rad) it needed 10.3
    iterations per step on the ``rocha_circuit`` lap, up to 26 in the hairpin, against 7.9 and at
    most 11 scaled, for the same solutions (within 1e-2 of each variable's range; measured on the
    lap's 526 QPs). The slowest steps were those QPs: the scaling is what keeps a step's time within
    twice the mean (``bench/bench_mpc_path_following.py``).
    """

    def __init__(self, st: OcpSettings, ocp: PathOcp) -> None:
        self._ocp = ocp
        n, stage = st.nodes, ocp._stage
        self._n, self._stage, self._nw = n, stage, ocp._nw
        self._jacobian_structure(ocp)
        # Stage blocks: states and inputs dense (the convexified block may fill entries the Hessian
        # had as zeros), the slacks diagonal (the cost is separable in them, the constraints linear).
        nv = NX + NU
        block = ca.diagcat(ca.Sparsity.dense(nv, nv), ca.Sparsity.diag(NZ))
        self._hess_sp = ca.diagcat(*([block] * n + [ca.Sparsity.dense(NX, NX)]))
        self._qp = ca.conic("rti_qp", st.qp_solver, {"h": self._hess_sp, "a": self._jac_sp}, _qp_options(st))
        self._iterations = st.sqp_iterations
        self._capped = st.qp_solver == "hpipm"  # HPIPM stops at QP_ITERATION_CAP
        self._stats: dict[str, Any] = {}
        self._scale = variable_scales(st)
        self._col_scale = np.concatenate([np.tile(self._scale, n), self._scale[:NX]])  # D, per entry of w
        self._weights = ocp.weights
        # Zero-copy evaluation of the stage functions: CasADi reads and writes these arrays in place
        # (column-major nonzeros), which saves the DM <-> NumPy conversions (about 1.3 ms per step).
        fn = ocp.stage_data
        self._stage_in = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._stage_out = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._stage_buf, self._stage_eval = _bind(fn, self._stage_in, self._stage_out)
        self._stage_in[5][:] = np.tile(self._weights, n)  # map() takes every input per stage
        # xi_k+1 of every stage, stage by stage, as positions in w.
        self._next_idx = ((np.arange(n)[:, None] + 1) * stage + np.arange(NX)).ravel()
        self._bind_qp()
        # The terminal cost's gradient and Hessian through a zero-copy buffer as well (0.1 ms per step).
        tf = ocp.terminal_data
        self._term_in = [np.zeros(tf.nnz_in(i)) for i in range(tf.n_in())]
        self._term_out = [np.zeros(tf.nnz_out(i)) for i in range(tf.n_out())]
        self._term_buf, self._term_eval = _bind(tf, self._term_in, self._term_out)
        self._term_in[2][:] = self._weights
        # The QP's Jacobian as a SciPy matrix over the QP's own input array (for the residual check).
        row, colind, shape = self._jac_csc
        self._jac_mat = scipy.sparse.csc_matrix((self._qp_in["a"], row, colind), shape=shape)
        if not np.shares_memory(self._jac_mat.data, self._qp_in["a"]):
            raise RuntimeError("scipy copied the QP Jacobian's data; the residual check would use stale values")
        # Levenberg-Marquardt term on the input steps (scaled variables; class docstring).
        self._damping = np.zeros(stage)
        self._damping[NX : NX + NU] = st.rti_input_damping

    def _jacobian_structure(self, ocp: PathOcp) -> None:
        """The NLP's constraint Jacobian from the stage blocks: d(stage k)/d(its own variables)
        (structural nonzeros of the dense stage output) and +I on xi_k+1 for the gap rows."""
        n, stage, ng_stage = self._n, self._stage, NX + NG_PATH
        r_loc, c_loc = (np.asarray(v, dtype=np.int64) for v in ocp.jacobian_pattern.get_triplet())
        ks = np.arange(n)[:, None]
        rows = np.concatenate([(ks * ng_stage + r_loc).ravel(), (ks * ng_stage + np.arange(NX)).ravel()])
        cols = np.concatenate([(ks * stage + c_loc).ravel(), ((ks + 1) * stage + np.arange(NX)).ravel()])
        # Source of each nonzero in [stage Jacobians (ng_stage x stage*n, column-major), 1.0].
        src = np.concatenate([((ks * stage + c_loc) * ng_stage + r_loc).ravel(),
                              np.full(n * NX, ng_stage * stage * n)])
        order = np.lexsort((rows, cols))  # CasADi stores column by column, rows ascending
        self._jac_sp = ca.Sparsity.triplet(n * ng_stage, self._nw, rows[order].tolist(), cols[order].tolist())
        self._jac_src = src[order]
        sp = self._jac_sp
        self._jac_csc = (np.asarray(sp.row(), dtype=np.int64), np.asarray(sp.colind(), dtype=np.int64), sp.shape)
        # Each nonzero's column scale: the QP's Jacobian is A D (class docstring).
        col_of_nz = np.repeat(np.arange(self._nw), np.diff(self._jac_csc[1]))
        self._jac_col_scale = variable_scales(self._ocp.settings)[col_of_nz % stage]

    def _bind_qp(self) -> None:
        """The QP, wrapped in an MX function so that it too is called through a zero-copy buffer
        (another 1.5 ms per step; the conic's own buffer kept returning its first solution)."""
        qp = self._qp
        syms = {name: ca.MX.sym(name, qp.sparsity_in(i)) for i, name in enumerate(qp.name_in())}
        sol = qp(**syms)
        wrapped = ca.Function("rti_qp_buffered", list(syms.values()), [sol["x"], sol["lam_a"], sol["lam_x"]],
                              list(syms), ["x", "lam_a", "lam_x"])
        self._qp_in = {name: np.zeros(wrapped.nnz_in(i)) for i, name in enumerate(wrapped.name_in())}
        self._qp_out = {name: np.zeros(wrapped.nnz_out(i)) for i, name in enumerate(wrapped.name_out())}
        self._qp_buf, self._qp_eval = _bind(wrapped, list(self._qp_in.values()), list(self._qp_out.values()))

    def _linearise(self, w: FloatArray, p: FloatArray, lam_g: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Cost gradient and constraint values at ``w``; the Jacobian and the convexified Hessian
        are written into the QP's input arrays."""
        n, stage = self._n, self._stage
        z, xn, kappa, v_ref, d_bound, _, lam = self._stage_in
        z[:] = w[: n * stage]  # column-major (stage x n): stage by stage, as in w
        xn[:] = w[self._next_idx]
        kappa[:], v_ref[:], d_bound[:] = p[:n], p[n : 2 * n], p[2 * n + 1 :]
        lam[:] = lam_g
        self._stage_eval()
        grad_s, con, jac, hess = self._stage_out
        self._term_in[0][:], self._term_in[1][:] = w[n * stage :], p[2 * n]
        self._term_eval()
        grad_t, ht = self._term_out[0], self._term_out[1].reshape(NX, NX)  # symmetric: either order
        grad = np.concatenate([grad_s, grad_t]) * self._col_scale
        self._qp_in["a"][:] = np.append(jac, 1.0)[self._jac_src] * self._jac_col_scale
        hs = hess.reshape(n, stage, stage)  # symmetric blocks: row- or column-major alike
        nv = NX + NU
        ds, dt = self._scale[:nv], self._scale[:NX]
        hv = _convexify(hs[:, :nv, :nv] * ds[None, :, None] * ds[None, None, :])
        hv = hv + np.diag(self._damping[:nv])[None]  # the QP is scaled: D H D
        hz = np.maximum(np.diagonal(hs[:, nv:, nv:], axis1=1, axis2=2), _EIGEN_FLOOR)  # slack scale is 1
        ht = _convexify((ht * dt[:, None] * dt[None, :])[None])[0]
        # Column-major nonzeros of the block diagonal: each stage's dense part, its slack diagonal.
        stages = np.concatenate([hv.reshape(n, -1), hz], axis=1)  # hv symmetric: rows = columns
        self._qp_in["h"][:] = np.concatenate([stages.ravel(), ht.T.reshape(-1)])
        return grad, con.copy()

    def __call__(self, **args: Any) -> dict[str, Any]:
        w = np.asarray(args["x0"], dtype=float)
        p = np.asarray(args["p"], dtype=float)
        lam_g = np.asarray(args.get("lam_g0", np.zeros(self._jac_sp.size1())), dtype=float)
        lam_x = np.asarray(args.get("lam_x0", np.zeros(self._nw)), dtype=float)
        ok = True
        qin, qout = self._qp_in, self._qp_out
        d = self._col_scale
        qp_iterations, capped = 0, False
        for _ in range(self._iterations):
            grad, gv = self._linearise(w, p, lam_g)
            qin["g"][:] = grad
            lbx, ubx = args["lbx"] - w, args["ubx"] - w
            qin["lba"][:], qin["uba"][:] = args["lbg"] - gv, args["ubg"] - gv
            qin["lbx"][:], qin["ubx"][:] = lbx / d, ubx / d
            self._qp_eval()
            qp_stats = self._qp_buf.stats()
            qp_iterations += int(qp_stats.get("iter_count", 0))
            capped = capped or (self._capped and int(qp_stats.get("iter_count", 0)) >= QP_ITERATION_CAP
                                and not bool(qp_stats.get("success", True)))
            dw = qout["x"] * d  # back from the scaled variables
            # Success = a finite step that satisfies the QP's constraints in their own units
            # (HPIPM's own status is kept in the stats); a failed interior-point solve does not.
            ax = self._jac_mat @ qout["x"]
            residual = max(float(np.max(qin["lba"] - ax)), float(np.max(ax - qin["uba"])),
                           float(np.max(lbx - dw)), float(np.max(dw - ubx)), 0.0)
            ok = ok and bool(np.all(np.isfinite(dw))) and residual <= _QP_RESIDUAL_TOL
            w = w + dw  # the full step: no line search in an RTI
            lam_g = qout["lam_a"].copy()
            lam_x = qout["lam_x"] / d
        self._stats = {
            "return_status": ("QP_iteration_limit" if capped else "Solve_Succeeded") if ok else "QP_failed",
            "success": ok,
            "iter_count": self._iterations,
            "qp_iter_count": qp_iterations,
        }
        return {"x": w, "lam_x": lam_x, "lam_g": lam_g}

    def stats(self) -> dict[str, Any]:
        """Status of the last call: ``return_status``, ``success``, ``iter_count``."""
        return self._stats
