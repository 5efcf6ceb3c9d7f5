"""A combustion engine: idle and maximum speed, full-load and motoring curves, fuel map, fuel, auxiliaries.

SI inside: rad/s, N m, W, kg/s, J/kg. The file format (rpm, g/h, MJ/kg) is read by
:mod:`solvers.vehicle_spec`. The engine refuses a fuel map that does not cover its full-load range
between idle and maximum speed (the map is never extrapolated), naming the first point it misses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from solvers.errors import ProblemError
from solvers.powertrain.fuel_map import FuelMap

__all__ = ["RPM_PER_RADPS", "Engine", "Fuel", "FullLoadCurve"]

FloatArray = npt.NDArray[np.float64]
RPM_PER_RADPS = 60.0 / (2.0 * math.pi)  # for messages only
# Speeds sampled between idle and maximum speed when the map's coverage is checked (plus every
# full-load breakpoint).
_COVERAGE_SAMPLES = 400


def _finite_pos(value: float, loc: tuple[str, ...], unit: str, *, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise ProblemError(f"must be a finite number {'>=' if allow_zero else '>'} 0 {unit}; got {value!r}", loc)


@dataclass(frozen=True, slots=True)
class Fuel:
    """Fuel properties: lower heating value (J/kg), density (kg/l), CO2 per kg burnt (kg/kg)."""

    name: str
    lower_heating_value_j_per_kg: float
    density_kg_per_l: float
    co2_kg_per_kg: float

    def __post_init__(self) -> None:
        loc = ("engine", "fuel")
        if not (math.isfinite(self.lower_heating_value_j_per_kg) and 1e6 <= self.lower_heating_value_j_per_kg <= 2e8):
            raise ProblemError(f"must be between 1 and 200 MJ/kg; got {self.lower_heating_value_j_per_kg / 1e6:g}",
                               (*loc, "lower_heating_value_j_per_kg"))
        if not (math.isfinite(self.density_kg_per_l) and 0.01 <= self.density_kg_per_l <= 2.0):
            raise ProblemError(f"must be between 0.01 and 2 kg/l; got {self.density_kg_per_l!r}",
                               (*loc, "density_kg_per_l"))
        _finite_pos(self.co2_kg_per_kg, (*loc, "co2_kg_per_kg"), "kg/kg", allow_zero=True)


@dataclass(frozen=True, slots=True)
class FullLoadCurve:
    """Full-load torque ``T_full(omega) >= 0`` and motoring (drag) torque ``T_mot(omega) <= 0`` (N m)
    at strictly increasing speeds (rad/s), linear between them."""

    speed_radps: tuple[float, ...]
    max_torque_nm: tuple[float, ...]
    motoring_torque_nm: tuple[float, ...]

    def __post_init__(self) -> None:
        loc = ("engine", "full_load")
        w = np.asarray(self.speed_radps, dtype=float)
        hi = np.asarray(self.max_torque_nm, dtype=float)
        lo = np.asarray(self.motoring_torque_nm, dtype=float)
        if w.ndim != 1 or w.size < 2 or hi.shape != w.shape or lo.shape != w.shape:
            raise ProblemError(
                f"needs at least 2 speeds and one max and one motoring torque per speed; got {w.size}, "
                f"{hi.size} and {lo.size}", loc)
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(hi)) and np.all(np.isfinite(lo))):
            raise ProblemError("must hold finite numbers only", loc)
        if np.any(np.diff(w) <= 0):
            i = int(np.argmax(np.diff(w) <= 0)) + 1
            raise ProblemError(f"speeds must increase strictly; point {i} follows a speed >= it", (*loc, "speed_rpm"))
        if np.any(hi < 0):
            raise ProblemError(f"must be >= 0 N m; minimum is {hi.min():g}", (*loc, "max_torque_nm"))
        if np.any(lo > 0):
            raise ProblemError(f"must be <= 0 N m (a drag); maximum is {lo.max():g}", (*loc, "motoring_torque_nm"))

    def max_torque(self, omega_radps: FloatArray | float) -> FloatArray:
        """``T_full(omega)`` (N m)."""
        return np.asarray(np.interp(omega_radps, self.speed_radps, self.max_torque_nm), dtype=float)

    def motoring_torque(self, omega_radps: FloatArray | float) -> FloatArray:
        """``T_mot(omega)`` (N m, <= 0)."""
        return np.asarray(np.interp(omega_radps, self.speed_radps, self.motoring_torque_nm), dtype=float)


@dataclass(frozen=True, slots=True)
class Engine:
    """Idle and maximum speed (rad/s), curves, fuel map, fuel, engine-driven auxiliaries (W),
    and whether it stops while the vehicle stands (stop-start)."""

    idle_speed_radps: float
    max_speed_radps: float
    full_load: FullLoadCurve
    fuel_map: FuelMap
    fuel: Fuel
    auxiliary_power_w: float = 0.0
    stop_start: bool = False

    def __post_init__(self) -> None:
        _finite_pos(self.idle_speed_radps, ("engine", "idle_speed_rpm"), "rad/s")
        if not (math.isfinite(self.max_speed_radps) and self.max_speed_radps > 1.2 * self.idle_speed_radps):
            raise ProblemError(
                f"must exceed the idle speed ({self.idle_speed_radps * RPM_PER_RADPS:.0f} rpm) by 20 % at least; "
                f"got {self.max_speed_radps * RPM_PER_RADPS:.0f} rpm", ("engine", "max_speed_rpm"))
        _finite_pos(self.auxiliary_power_w, ("engine", "auxiliary_power_w"), "W", allow_zero=True)
        fl = self.full_load
        if fl.speed_radps[0] > self.idle_speed_radps + 1e-9 or fl.speed_radps[-1] < self.max_speed_radps - 1e-9:
            raise ProblemError(
                f"covers {fl.speed_radps[0] * RPM_PER_RADPS:.0f}..{fl.speed_radps[-1] * RPM_PER_RADPS:.0f} rpm but "
                f"must cover idle to maximum speed, {self.idle_speed_radps * RPM_PER_RADPS:.0f}.."
                f"{self.max_speed_radps * RPM_PER_RADPS:.0f} rpm", ("engine", "full_load", "speed_rpm"))
        aux_t = self.auxiliary_power_w / self.idle_speed_radps
        if aux_t > float(fl.max_torque(self.idle_speed_radps)):
            raise ProblemError(
                f"needs {aux_t:.0f} N m at idle, more than the engine's full load there "
                f"({float(fl.max_torque(self.idle_speed_radps)):.0f} N m)", ("engine", "auxiliary_power_w"))
        self._check_coverage()

    def _check_coverage(self) -> None:
        """The fuel map must hold every point from zero torque to full load, idle to maximum speed."""
        fl = self.full_load
        w = np.linspace(self.idle_speed_radps, self.max_speed_radps, _COVERAGE_SAMPLES)
        inner = [x for x in fl.speed_radps if self.idle_speed_radps < x < self.max_speed_radps]
        w = np.unique(np.concatenate([w, inner]))
        t_hi = fl.max_torque(w)
        # The hull is convex: both ends of each vertical segment inside means the segment is.
        for torque, what in ((np.zeros_like(w), "zero torque"), (t_hi, "full load")):
            ok = self.fuel_map.covers(w, torque)
            if not ok.all():
                i = int(np.argmin(ok))
                lo, hi = self.fuel_map.speed_range_radps
                raise ProblemError(
                    f"does not cover the engine's range: at {w[i] * RPM_PER_RADPS:.0f} rpm, {what} "
                    f"({torque[i]:.0f} N m) lies outside the map's points (speeds {lo * RPM_PER_RADPS:.0f}.."
                    f"{hi * RPM_PER_RADPS:.0f} rpm); the map is never extrapolated: extend it, or lower "
                    f"max_speed_rpm to where it ends", self.fuel_map.loc)

    def idle_torque_nm(self) -> float:
        """Torque (N m) the idling engine gives its auxiliaries."""
        return self.auxiliary_power_w / self.idle_speed_radps

    def idle_fuel_rate_kg_per_s(self) -> float:
        """Fuel rate (kg/s) while idling (0 with stop-start)."""
        if self.stop_start:
            return 0.0
        return float(self.fuel_map(self.idle_speed_radps, self.idle_torque_nm()))
