"""The conventional powertrain: an engine behind a multi-gear transmission (vehicle-model.md,
"Conventional powertrain").

Per interval of mean speed ``v`` and wheel force ``F_w``, in gear ``g`` (ratio ``G_g``, final drive
``G_fd``, wheel radius ``r``, efficiency ``eta``)::

    omega_g = v G_g G_fd / r
    T_g     = F_w r / (G_g G_fd eta) + P_aux / omega_g     (F_w >= 0)
    T_g     = F_w r eta / (G_g G_fd) + P_aux / omega_g     (F_w <  0)

A gear is usable when ``omega_idle <= omega_g <= omega_max`` and ``T_g <= T_full(omega_g)``. Fuel
rate from the map for ``T_g >= 0``; fuel cut-off (0) for ``T_g < 0``; below the motoring torque the
engine brake gives ``T_mot``, the retarder (optional, after the gearbox) the next part, the service
brake the rest. Launch: while ``omega_1 < omega_idle`` the engine turns at idle in first gear and
the clutch slips (it passes ``T_1``; the slip power ``T_1 (omega_idle - omega_1)`` is lost); while
braking at such speeds the clutch is open and the engine idles. Standing still the engine idles
(or is off with stop-start).

Gear choice when the plan gives none (the bottom level of Hamednia et al.'s bi-level program): the
usable gear of least fuel rate; on a tie (fuel rates within ``FUEL_TIE_RTOL``) the one needing the
least service brake, then the higher gear. So with ``F_w < 0`` (all cut off) the highest gear whose
engine brake suffices, or, when none does, the one that brakes most. No usable gear: the interval is
a miss (flagged, never clipped): the demanded torque is reported in the gear of least overload, and
its fuel rate is the map's at that gear's full load (a lower bound).

The one definition of these equations is the compiled :func:`respond_fast` (:func:`respond_one` takes
the same with all of :meth:`ConventionalPowertrain.kernel_args`); :meth:`ConventionalPowertrain.respond`,
:meth:`ConventionalPowertrain.gear_options` and the evaluation model's fused pass call it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from solvers.errors import ProblemError
from solvers.powertrain.engine import Engine, Fuel
from solvers.powertrain.fuel_map import fuel_rate
from solvers.vehicle import (
    MIN_DRIVELINE_EFFICIENCY,
    MIN_GEAR_RATIO,
    MIN_WHEEL_RADIUS_M,
    PowertrainKind,
    PowertrainResponse,
)

__all__ = ["FUEL_TIE_RTOL", "ConventionalPowertrain", "Retarder", "Transmission"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

FUEL_TIE_RTOL = 1e-9  # fuel rates this close (relative) are a tie between gears
_BRAKE_TIE_N = 1e-6  # service-brake forces this close (N) are a tie
MAX_GEARS = 32


@dataclass(frozen=True, slots=True)
class Transmission:
    """Wheel radius (m), final drive ratio, gear ratios ``G_1 > ... > G_n``, efficiency in (0, 1]."""

    wheel_radius_m: float
    final_drive_ratio: float
    gear_ratios: tuple[float, ...]
    efficiency: float

    def __post_init__(self) -> None:
        loc = ("transmission",)
        if not (math.isfinite(self.wheel_radius_m) and self.wheel_radius_m >= MIN_WHEEL_RADIUS_M):
            raise ProblemError(f"must be a finite number >= {MIN_WHEEL_RADIUS_M:g} m; got {self.wheel_radius_m!r}",
                               (*loc, "wheel_radius_m"))
        if not (math.isfinite(self.final_drive_ratio) and self.final_drive_ratio >= MIN_GEAR_RATIO):
            raise ProblemError(f"must be a finite number >= {MIN_GEAR_RATIO:g}; got {self.final_drive_ratio!r}",
                               (*loc, "final_drive_ratio"))
        g = self.gear_ratios
        if not (1 <= len(g) <= MAX_GEARS) or not all(math.isfinite(x) and x >= MIN_GEAR_RATIO for x in g):
            raise ProblemError(f"must be 1 to {MAX_GEARS} finite ratios >= {MIN_GEAR_RATIO:g}", (*loc, "gear_ratios"))
        for i in range(1, len(g)):
            if not g[i] < g[i - 1]:
                raise ProblemError(f"must decrease strictly (first gear first); gear {i + 1} ({g[i]:g}) follows "
                                   f"{g[i - 1]:g}", (*loc, "gear_ratios"))
        if not (math.isfinite(self.efficiency) and MIN_DRIVELINE_EFFICIENCY <= self.efficiency <= 1):
            raise ProblemError(f"must be a fraction in [{MIN_DRIVELINE_EFFICIENCY:g}, 1]; got {self.efficiency!r}",
                               (*loc, "efficiency"))


@dataclass(frozen=True, slots=True)
class Retarder:
    """A driveline retarder after the gearbox (turning at ``v G_fd / r``): torque (N m) and power (W) caps."""

    max_torque_nm: float
    max_power_w: float

    def __post_init__(self) -> None:
        for name, unit in (("max_torque_nm", "N m"), ("max_power_w", "W")):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ProblemError(f"must be a finite number >= 0 {unit}; got {value!r}", ("retarder", name))


# Parameter vector of the kernel (indices).
_P_R, _P_GFD, _P_ETA, _P_IDLE, _P_MAX, _P_AUX, _P_RET_T, _P_RET_P, _P_STOPSTART = range(9)


@dataclass(frozen=True, slots=True)
class ConventionalPowertrain:
    """An engine, a transmission and an optional retarder (see the module docstring)."""

    transmission: Transmission
    engine: Engine
    retarder: Retarder | None = None

    @property
    def kind(self) -> PowertrainKind:
        return "conventional"

    @property
    def fuel(self) -> Fuel:
        return self.engine.fuel

    @property
    def auxiliary_power_w(self) -> float:
        """Engine-driven auxiliaries (W)."""
        return self.engine.auxiliary_power_w

    @property
    def max_engine_speed_radps(self) -> float:
        return self.engine.max_speed_radps

    @property
    def gear_count(self) -> int:
        return len(self.transmission.gear_ratios)

    def standstill_power_w(self) -> float:
        """Fuel power (W) of the idling engine, 0 with stop-start."""
        return self.engine.idle_fuel_rate_kg_per_s() * self.engine.fuel.lower_heating_value_j_per_kg

    def kernel_args(self) -> tuple[npt.NDArray[Any], ...]:
        """Parameters, gear ratios, full-load curve and fuel-map arrays of the compiled kernel."""
        tr, en = self.transmission, self.engine
        ret = self.retarder
        par = np.array([
            tr.wheel_radius_m, tr.final_drive_ratio, tr.efficiency, en.idle_speed_radps, en.max_speed_radps,
            en.auxiliary_power_w, ret.max_torque_nm if ret else 0.0, ret.max_power_w if ret else 0.0,
            1.0 if en.stop_start else 0.0,
        ])
        fl = en.full_load
        return (par, np.asarray(tr.gear_ratios, dtype=float), np.asarray(fl.speed_radps, dtype=float),
                np.asarray(fl.max_torque_nm, dtype=float), np.asarray(fl.motoring_torque_nm, dtype=float),
                *en.fuel_map.kernel_args())

    def respond(self, speed_mps: FloatArray, wheel_force_n: FloatArray) -> PowertrainResponse:
        """The engine's response with the optimal-gear rule (a speed of 0 is standing still)."""
        return self.respond_in_gears(speed_mps, wheel_force_n, None)

    def respond_in_gears(
        self, speed_mps: FloatArray, wheel_force_n: FloatArray, gears: IntArray | None
    ) -> PowertrainResponse:
        """The response in the gears given (1-based; 0 = choose by the rule); an unusable gear is a miss."""
        v, f = np.broadcast_arrays(np.asarray(speed_mps, dtype=float), np.asarray(wheel_force_n, dtype=float))
        shape = v.shape
        v = np.ascontiguousarray(v.ravel())
        f = np.ascontiguousarray(f.ravel())
        n = v.size
        forced = np.zeros(n, dtype=np.int64) if gears is None else np.ascontiguousarray(
            np.broadcast_to(np.asarray(gears, dtype=np.int64), shape).ravel())
        if forced.size and (forced.min() < 0 or forced.max() > self.gear_count):
            raise ProblemError(f"gears must be 0 (free) or 1..{self.gear_count}", ("profile", "gear"))
        out = np.empty((7, n))
        gear = np.empty(n, dtype=np.int64)
        miss = np.empty(n, dtype=np.bool_)
        par, ratios, fl_w, fl_max, fl_mot, lookup = self.kernel_args()[:6]
        _respond_many(v, f, forced, par, ratios, fl_w, fl_max, fl_mot, lookup, out, gear, miss)
        lhv = self.engine.fuel.lower_heating_value_j_per_kg
        fuel = out[4].reshape(shape)
        return PowertrainResponse(
            torque_nm=out[0].reshape(shape),
            omega_radps=out[1].reshape(shape),
            brake_force_n=out[2].reshape(shape),
            loss_w=out[6].reshape(shape),
            electric_power_w=np.zeros(shape),
            max_torque_nm=out[3].reshape(shape),
            min_torque_nm=out[5].reshape(shape),
            miss=miss.reshape(shape),
            source_power_w=fuel * lhv,
            gear=gear.reshape(shape),
            fuel_rate_kg_per_s=fuel,
        )

    def gear_options(self, speed_mps: float, wheel_force_n: float) -> list[tuple[int, float, bool]]:
        """Every gear at one operating point: ``(gear, fuel rate kg/s, usable)`` (for tests and reports)."""
        res = []
        for g in range(1, self.gear_count + 1):
            r = self.respond_in_gears(np.array([speed_mps]), np.array([wheel_force_n]), np.array([g]))
            assert r.fuel_rate_kg_per_s is not None
            res.append((g, float(r.fuel_rate_kg_per_s[0]), not bool(r.miss[0])))
        return res

    def max_wheel_force_n(self, speed_mps: FloatArray) -> FloatArray:
        """Largest traction force (N) over the usable gears at this speed (0 above the top speed)."""
        v = np.ascontiguousarray(np.asarray(speed_mps, dtype=float).ravel())
        out = np.empty(v.size)
        args = self.kernel_args()
        _max_force_many(v, args[0], args[1], args[2], args[3], out)
        return out.reshape(np.shape(speed_mps))

    def max_regen_wheel_force_n(self, speed_mps: FloatArray) -> FloatArray:
        """An engine recovers nothing: 0 N."""
        return np.zeros(np.shape(speed_mps))

    def top_speed_mps(self) -> float:
        """Highest speed (m/s) at maximum engine speed in top gear."""
        tr = self.transmission
        return self.engine.max_speed_radps * tr.wheel_radius_m / (tr.gear_ratios[-1] * tr.final_drive_ratio)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _lin(x: float, xs: FloatArray, ys: FloatArray) -> float:  # pragma: no cover - compiled
    """``np.interp(x, xs, ys)`` for one scalar (constant beyond the ends), without allocating."""
    n = xs.size
    if x <= xs[0]:
        return float(ys[0])
    if x >= xs[n - 1]:
        return float(ys[n - 1])
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    t = (x - xs[lo]) / (xs[hi] - xs[lo])
    return float(ys[lo] + t * (ys[hi] - ys[lo]))


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _engine_torque(f: float, k: float, eta: float, aux: float, w: float) -> float:  # pragma: no cover
    """``T_g`` (N m) for wheel force ``f`` (N), ``k = r / (G_g G_fd)`` (m), engine speed ``w`` (rad/s)."""
    return (f * k / eta if f >= 0 else f * k * eta) + aux / w


@numba.njit(cache=True, nogil=True, error_model="numpy")
def respond_one(
    v: float, f: float, forced: int, par: FloatArray, ratios: FloatArray, fl_w: FloatArray, fl_max: FloatArray,
    fl_mot: FloatArray, lookup: FloatArray, scale: FloatArray, transform: FloatArray, simplices: FloatArray,
    values: FloatArray, ptr: IntArray, idx: IntArray, res: FloatArray,
) -> tuple[int, bool]:  # pragma: no cover - compiled; tested through respond()
    """:func:`respond_fast` taking all of :meth:`ConventionalPowertrain.kernel_args` (the fuel map's
    tables after its lookup are not read)."""
    return respond_fast(v, f, forced, par, ratios, fl_w, fl_max, fl_mot, lookup, res)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def respond_fast(
    v: float, f: float, forced: int, par: FloatArray, ratios: FloatArray, fl_w: FloatArray, fl_max: FloatArray,
    fl_mot: FloatArray, fm: FloatArray, res: FloatArray,
) -> tuple[int, bool]:  # pragma: no cover - compiled; tested through respond()
    """One interval: writes (torque, omega, service brake, T_full, fuel rate, T_mot, slip/brake loss)
    into ``res`` and returns (gear, miss). ``forced`` 0 lets the rule choose; ``fm`` is the fuel
    map's lookup (:attr:`~solvers.powertrain.fuel_map.FuelMap.lookup`). The one definition of the
    rule: a hot loop calls it with these few arrays (each array argument costs a reference count
    per call)."""
    r, gfd, eta, idle, wmax, aux = par[0], par[1], par[2], par[3], par[4], par[5]
    ret_t, ret_p, stop_start = par[6], par[7], par[8]
    n_g = ratios.size
    if v <= 0.0:  # standing still: idling (or off), neutral
        t_idle = aux / idle
        res[0] = t_idle if stop_start == 0.0 else 0.0
        res[1] = idle if stop_start == 0.0 else 0.0
        res[2] = 0.0
        res[3] = _lin(idle, fl_w, fl_max)
        res[4] = 0.0 if stop_start != 0.0 else fuel_rate(idle, t_idle, fm)
        res[5] = _lin(idle, fl_w, fl_mot)
        res[6] = 0.0
        return 0, False
    w1 = v * ratios[0] * gfd / r
    if w1 < idle and forced <= 1:
        # Launch in first gear, the engine at idle, the clutch slipping (or open while braking).
        k = r / (ratios[0] * gfd)
        t_full = _lin(idle, fl_w, fl_max)
        if f >= 0:
            t_clutch = f * k / eta
            torque = t_clutch + aux / idle
            res[2] = 0.0
            res[6] = t_clutch * (idle - w1)
        else:
            torque = aux / idle
            res[2] = -f
            res[6] = 0.0
        res[0] = torque
        res[1] = idle
        res[3] = t_full
        res[5] = _lin(idle, fl_w, fl_mot)
        over = torque > t_full * (1 + 1e-9) + 1e-9
        res[4] = fuel_rate(idle, min(torque, t_full), fm)
        return 1, over
    # Gears: the rule's choice, or the forced one.
    best = -1
    best_fuel = math.inf
    best_brake = math.inf
    fb = -1  # fallback for a miss: least overload among speed-admissible gears
    fb_over = math.inf
    g_lo = 0 if forced == 0 else forced - 1
    g_hi = n_g if forced == 0 else forced
    bt = 0.0
    bw = 0.0
    btf = 0.0
    bb = 0.0
    for g in range(g_lo, g_hi):
        w = v * ratios[g] * gfd / r
        if w < idle * (1 - 1e-12):
            break  # ratios decrease: every higher gear turns the engine slower still
        if w > wmax * (1 + 1e-12):
            continue
        k = r / (ratios[g] * gfd)
        t = _engine_torque(f, k, eta, aux, w)
        t_full = _lin(w, fl_w, fl_max)
        overload = t - t_full
        if overload > 1e-9 * abs(t_full) + 1e-9:
            if overload < fb_over:
                fb_over = overload
                fb = g
            continue
        if t >= 0:
            fuel = fuel_rate(w, t, fm)
            brake = 0.0
            t_eng = t
        else:
            fuel = 0.0
            t_eng = max(t, _lin(w, fl_w, fl_mot))
            # Deficit at the engine to wheel force, then the retarder, then the service brake.
            deficit = (t_eng - t) / (k * eta)
            if ret_t > 0 or ret_p > 0:
                w_prop = v * gfd / r
                t_ret = min(ret_t, ret_p / w_prop)
                deficit = max(deficit - t_ret * gfd / (r * eta), 0.0)
            brake = deficit
        tie = abs(fuel - best_fuel) <= 1e-9 * max(abs(fuel), abs(best_fuel)) + 1e-15
        better = best < 0 or (fuel < best_fuel and not tie) or (tie and brake < best_brake - _BRAKE_TIE_N) or (
            tie and abs(brake - best_brake) <= _BRAKE_TIE_N)  # the later (higher) gear wins a full tie
        if better:
            best, best_fuel, best_brake = g, fuel, brake
            bt, bw, btf, bb = t_eng, w, t_full, brake
    if best >= 0:
        # The motoring torque only where it is used (braking) and for the chosen gear's report.
        btm = _lin(bw, fl_w, fl_mot)
        res[0], res[1], res[2], res[3], res[4], res[5], res[6] = bt, bw, bb, btf, best_fuel, btm, 0.0
        return best + 1, False
    # A miss: no usable gear. Report the demand in the gear of least overload (or the top / forced gear).
    g = fb if fb >= 0 else (g_hi - 1)
    w = v * ratios[g] * gfd / r
    k = r / (ratios[g] * gfd)
    t = _engine_torque(f, k, eta, aux, w)
    wq = min(max(w, idle), wmax)
    t_full = _lin(wq, fl_w, fl_max)
    res[0] = t
    res[1] = w
    res[2] = 0.0
    # Beyond the speed range there is no torque at all; the flag shows against T_full there.
    res[3] = t_full if idle * (1 - 1e-12) <= w <= wmax * (1 + 1e-12) else 0.0
    res[4] = fuel_rate(wq, min(max(t, 0.0), t_full), fm) \
        if t >= 0 else 0.0
    res[5] = _lin(wq, fl_w, fl_mot)
    res[6] = 0.0
    return g + 1, True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _respond_many(
    v: FloatArray, f: FloatArray, forced: IntArray, par: FloatArray, ratios: FloatArray, fl_w: FloatArray,
    fl_max: FloatArray, fl_mot: FloatArray, fm: FloatArray, out: FloatArray, gear: IntArray, miss: BoolArray,
) -> None:  # pragma: no cover - compiled
    res = np.empty(7)
    for i in range(v.size):
        g, m = respond_fast(v[i], f[i], forced[i], par, ratios, fl_w, fl_max, fl_mot, fm, res)
        for q in range(7):
            out[q, i] = res[q]
        gear[i] = g
        miss[i] = m


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _max_force_many(
    v: FloatArray, par: FloatArray, ratios: FloatArray, fl_w: FloatArray, fl_max: FloatArray, out: FloatArray
) -> None:  # pragma: no cover - compiled
    r, gfd, eta, idle, wmax, aux = par[0], par[1], par[2], par[3], par[4], par[5]
    for i in range(v.size):
        vi = max(v[i], 0.0)
        best = 0.0
        w1 = vi * ratios[0] * gfd / r
        if w1 < idle:
            best = (_lin(idle, fl_w, fl_max) - aux / idle) * eta * ratios[0] * gfd / r
        else:
            for g in range(ratios.size):
                w = vi * ratios[g] * gfd / r
                if w < idle * (1 - 1e-12) or w > wmax * (1 + 1e-12):
                    continue
                best = max(best, (_lin(w, fl_w, fl_max) - aux / w) * eta * ratios[g] * gfd / r)
        out[i] = max(best, 0.0)
