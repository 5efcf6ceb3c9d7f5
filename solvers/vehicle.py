"""Vehicle model: mass, road load, and a powertrain behind a small protocol.

Everything is SI: kg, N, m, rad/s, N m, W, J. The evaluation model (``solvers.evaluate``) asks
the vehicle's :class:`Powertrain` one question, vectorised over intervals: *given the mean speed
and the wheel force demanded, what does the battery see?* A single-gear electric powertrain
(:class:`ElectricPowertrain`) answers it here; the multi-gear conventional one (engine fuel map,
gearbox) in :mod:`solvers.powertrain.conventional`, behind the same protocol.

All classes are frozen dataclasses validated on construction; a bad field raises
:class:`~solvers.errors.ProblemError` naming the field as spelt here (SI, e.g. ``motor.max_power_w``)
and the range expected. The file format with kW and kWh keys is read by :mod:`solvers.vehicle_spec`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt
from scipy.interpolate import RegularGridInterpolator

from solvers.errors import ProblemError

__all__ = [
    "GRAVITY_MPS2",
    "Battery",
    "Chassis",
    "Driveline",
    "ElectricPowertrain",
    "LossModel",
    "MapLoss",
    "Motor",
    "PolynomialLoss",
    "Powertrain",
    "PowertrainKind",
    "PowertrainResponse",
    "QuadraticLoss",
    "RoadLoad",
    "Vehicle",
]

GRAVITY_MPS2 = 9.81  # the value the seed papers use (Hamednia Table I)

FloatArray = npt.NDArray[np.float64]


def _check_positive(
    value: float, loc: tuple[str, ...], unit: str, *, allow_zero: bool = False, minimum: float = 0.0
) -> None:
    """``value`` finite and > 0 (>= 0 with ``allow_zero``), and at least ``minimum`` (a physical floor:
    below it a number is a typo or a unit slip, and the arithmetic downstream would divide by ~0)."""
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0) and value >= minimum
    if not ok:
        need = f">= {minimum:g}" if minimum > 0 else (">= 0" if allow_zero else "> 0")
        raise ProblemError(f"must be a finite number {need} {unit}; got {value!r}", loc)


# Physical floors of the powertrain's numbers (SI): smaller values are typos or unit slips.
MIN_WHEEL_RADIUS_M = 0.05
MIN_GEAR_RATIO = 0.05
MIN_DRIVELINE_EFFICIENCY = 0.3
MIN_MOTOR_TORQUE_NM = 0.1
MIN_MOTOR_POWER_W = 10.0
MIN_BATTERY_CAPACITY_J = 3.6e4  # 0.01 kWh
MIN_FRONTAL_AREA_M2 = 0.01


# --- road load -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RoadLoad:
    """Road load ``F = f0 cos(theta) + f1 v + f2 v^2`` (N, N/(m/s), N/(m/s)^2) on a flat road.

    Build from coast-down coefficients directly, or from physical ones with :meth:`physical`.
    """

    f0_n: float
    f1_n_per_mps: float
    f2_n_per_mps2: float

    def __post_init__(self) -> None:
        _check_positive(self.f0_n, ("road_load", "f0_n"), "N", allow_zero=True)
        _check_positive(self.f1_n_per_mps, ("road_load", "f1_n_per_mps"), "N/(m/s)", allow_zero=True)
        _check_positive(self.f2_n_per_mps2, ("road_load", "f2_n_per_mps2"), "N/(m/s)^2", allow_zero=True)

    @classmethod
    def physical(
        cls,
        *,
        mass_kg: float,
        rolling_resistance: float,
        drag_coefficient: float,
        frontal_area_m2: float,
        air_density_kg_m3: float = 1.2,
    ) -> RoadLoad:
        """``f0 = c_r m g``, ``f1 = 0``, ``f2 = rho c_d A / 2`` (vehicle-model.md)."""
        if not (math.isfinite(rolling_resistance) and 0 <= rolling_resistance < 0.1):
            raise ProblemError(
                f"must be a dimensionless coefficient in [0, 0.1); got {rolling_resistance!r}",
                ("road_load", "rolling_resistance"),
            )
        if not (math.isfinite(drag_coefficient) and 0 <= drag_coefficient < 3):
            raise ProblemError(
                f"must be a dimensionless coefficient in [0, 3); got {drag_coefficient!r}",
                ("road_load", "drag_coefficient"),
            )
        _check_positive(frontal_area_m2, ("road_load", "frontal_area_m2"), "m^2", minimum=MIN_FRONTAL_AREA_M2)
        _check_positive(air_density_kg_m3, ("road_load", "air_density_kg_m3"), "kg/m^3")
        return cls(
            f0_n=rolling_resistance * mass_kg * GRAVITY_MPS2,
            f1_n_per_mps=0.0,
            f2_n_per_mps2=0.5 * air_density_kg_m3 * drag_coefficient * frontal_area_m2,
        )


# --- driveline, motor, battery, chassis ----------------------------------------------------


@dataclass(frozen=True, slots=True)
class Driveline:
    """Single fixed gear: wheel radius (m), overall ratio motor/wheel, efficiency in (0, 1]."""

    wheel_radius_m: float
    gear_ratio: float
    efficiency: float

    def __post_init__(self) -> None:
        _check_positive(self.wheel_radius_m, ("driveline", "wheel_radius_m"), "m", minimum=MIN_WHEEL_RADIUS_M)
        _check_positive(self.gear_ratio, ("driveline", "gear_ratio"), "(ratio)", minimum=MIN_GEAR_RATIO)
        if not (math.isfinite(self.efficiency) and MIN_DRIVELINE_EFFICIENCY <= self.efficiency <= 1):
            raise ProblemError(f"must be a fraction in [{MIN_DRIVELINE_EFFICIENCY:g}, 1]; got {self.efficiency!r}",
                               ("driveline", "efficiency"))


@runtime_checkable
class LossModel(Protocol):
    """Motor + inverter loss of one motor, ``loss_w(omega_radps, torque_nm) >= 0`` (W)."""

    def loss_w(self, omega_radps: FloatArray, torque_nm: FloatArray) -> FloatArray: ...


@dataclass(frozen=True, slots=True)
class QuadraticLoss:
    """``k0 + k1 omega + k2 omega^2 + kT T^2`` (W), per motor."""

    k0_w: float
    k1_w_per_radps: float
    k2_w_per_radps2: float
    kt_w_per_nm2: float
    type: Literal["quadratic"] = "quadratic"

    def __post_init__(self) -> None:
        for name, unit in (
            ("k0_w", "W"),
            ("k1_w_per_radps", "W/(rad/s)"),
            ("k2_w_per_radps2", "W/(rad/s)^2"),
            ("kt_w_per_nm2", "W/(N m)^2"),
        ):
            _check_positive(getattr(self, name), ("motor", "loss", name), unit, allow_zero=True)

    def loss_w(self, omega_radps: FloatArray, torque_nm: FloatArray) -> FloatArray:
        w = np.asarray(omega_radps, dtype=float)
        t = np.asarray(torque_nm, dtype=float)
        loss = self.k0_w + w * (self.k1_w_per_radps + self.k2_w_per_radps2 * w) + self.kt_w_per_nm2 * t * t
        return np.asarray(loss, dtype=float)


@dataclass(frozen=True, slots=True)
class PolynomialLoss:
    """``sum_{n<=5, m<=2} p[n][m] omega^n T^m`` (W), per motor (Rocha et al., eq. 3).

    ``p`` has up to 6 rows (powers of omega) of up to 3 entries (powers of T); missing entries are 0.
    The polynomial is the user's; a negative value anywhere on the envelope is rejected by
    :class:`Motor`, since a loss cannot be negative.
    """

    p: tuple[tuple[float, ...], ...]
    type: Literal["polynomial"] = "polynomial"
    coefficients: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (1 <= len(self.p) <= 6) or any(not (1 <= len(row) <= 3) for row in self.p):
            raise ProblemError(
                "must be a list of 1 to 6 rows (omega^0..omega^5), each of 1 to 3 numbers (T^0..T^2)",
                ("motor", "loss", "p"),
            )
        c = np.zeros((6, 3))
        for n, row in enumerate(self.p):
            for m, value in enumerate(row):
                if not math.isfinite(value):
                    raise ProblemError(f"p[{n}][{m}] must be finite; got {value!r}", ("motor", "loss", "p"))
                c[n, m] = value
        object.__setattr__(self, "coefficients", c)

    def loss_w(self, omega_radps: FloatArray, torque_nm: FloatArray) -> FloatArray:
        w = np.asarray(omega_radps, dtype=float)
        t = np.asarray(torque_nm, dtype=float)
        c = self.coefficients
        # Horner in omega for each power of T.
        by_t = [np.polynomial.polynomial.polyval(w, c[:, m]) for m in range(3)]
        return np.asarray(by_t[0] + t * (by_t[1] + t * by_t[2]), dtype=float)


@dataclass(frozen=True, slots=True)
class MapLoss:
    """A measured table over (omega, T), interpolated bilinearly, per motor.

    Give either ``loss_w`` (W) or ``efficiency`` (in (0, 1]); shape ``(len(speed), len(torque))``.
    From efficiency: loss = |omega T| (1/eta - 1) motoring, |omega T| (1 - eta) generating.
    Queries outside the table are clamped to its edge (the motor envelope should lie inside it;
    :class:`Motor` checks that the table covers the envelope).
    """

    speed_radps: tuple[float, ...]
    torque_nm: tuple[float, ...]
    loss_w_table: tuple[tuple[float, ...], ...] | None = None
    efficiency_table: tuple[tuple[float, ...], ...] | None = None
    type: Literal["map"] = "map"
    _interp: RegularGridInterpolator = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        loc = ("motor", "loss")
        w = np.asarray(self.speed_radps, dtype=float)
        t = np.asarray(self.torque_nm, dtype=float)
        for name, grid, unit in (("speed_radps", w, "rad/s"), ("torque_nm", t, "N m")):
            if grid.ndim != 1 or grid.size < 2 or not np.all(np.isfinite(grid)):
                raise ProblemError(f"needs at least 2 finite values in {unit}", (*loc, name))
            if np.any(np.diff(grid) <= 0):
                i = int(np.argmax(np.diff(grid) <= 0))
                raise ProblemError(
                    f"must be strictly increasing; value {i + 1} ({grid[i + 1]:g}) follows {grid[i]:g}",
                    (*loc, name),
                )
        if w[0] < 0:
            raise ProblemError(f"must start at >= 0 rad/s; got {w[0]:g}", (*loc, "speed_radps"))
        if (self.loss_w_table is None) == (self.efficiency_table is None):
            raise ProblemError("give exactly one of loss_w or efficiency", loc)
        name = "loss_w" if self.loss_w_table is not None else "efficiency"
        rows = self.loss_w_table if self.loss_w_table is not None else self.efficiency_table
        assert rows is not None
        # A ragged table (rows of different lengths) is no array: say which row, before NumPy refuses it.
        lengths = [len(row) if np.ndim(row) == 1 else -1 for row in rows]
        if len(rows) != w.size or any(n != t.size for n in lengths):
            i = next((i for i, n in enumerate(lengths) if n != t.size), len(rows))
            raise ProblemError(
                f"must have one row per speed_radps value ({w.size}), each with one value per torque_nm value "
                f"({t.size}); got {len(rows)} rows" + (f", row {i} with {lengths[i]} values" if i < len(rows)
                                                       and lengths[i] >= 0 else ""),
                (*loc, name) if i >= len(rows) else (*loc, name, i),
            )
        table = np.asarray(rows, dtype=float)
        if table.shape != (w.size, t.size):
            raise ProblemError(
                f"must have shape (len(speed_radps), len(torque_nm)) = ({w.size}, {t.size}); got {table.shape}",
                (*loc, name),
            )
        if not np.all(np.isfinite(table)):
            raise ProblemError("must hold finite numbers only", (*loc, name))
        if name == "loss_w" and np.any(table < 0):
            raise ProblemError(f"losses must be >= 0 W; minimum is {table.min():g}", (*loc, name))
        if name == "efficiency" and (np.any(table <= 0) or np.any(table > 1)):
            raise ProblemError(
                f"efficiencies must lie in (0, 1]; range given is [{table.min():g}, {table.max():g}]",
                (*loc, name),
            )
        interp = RegularGridInterpolator((w, t), table, method="linear", bounds_error=False)
        object.__setattr__(self, "_interp", interp)

    def loss_w(self, omega_radps: FloatArray, torque_nm: FloatArray) -> FloatArray:
        w = np.asarray(omega_radps, dtype=float)
        t = np.asarray(torque_nm, dtype=float)
        wq = np.clip(w, self.speed_radps[0], self.speed_radps[-1])
        tq = np.clip(t, self.torque_nm[0], self.torque_nm[-1])
        shape = np.broadcast_shapes(wq.shape, tq.shape)
        pts = np.stack([np.broadcast_to(wq, shape).ravel(), np.broadcast_to(tq, shape).ravel()], axis=-1)
        value = self._interp(pts).reshape(shape)
        if self.loss_w_table is not None:
            return np.asarray(value, dtype=float)
        mech = np.abs(np.broadcast_to(w, shape) * np.broadcast_to(t, shape))
        motoring = np.broadcast_to(t, shape) >= 0
        return np.asarray(np.where(motoring, mech * (1.0 / value - 1.0), mech * (1.0 - value)), dtype=float)


@dataclass(frozen=True, slots=True)
class Motor:
    """``count`` identical motors sharing torque equally; limits and loss are per motor.

    Torque in N m, power in W. The totals of the envelope are ``count`` times these values.
    """

    count: int
    max_torque_nm: float
    max_power_w: float
    max_regen_torque_nm: float
    max_regen_power_w: float
    loss: QuadraticLoss | PolynomialLoss | MapLoss

    def __post_init__(self) -> None:
        if not (isinstance(self.count, int) and 1 <= self.count <= 16):
            raise ProblemError(f"must be a whole number from 1 to 16; got {self.count!r}", ("motor", "count"))
        _check_positive(self.max_torque_nm, ("motor", "max_torque_nm"), "N m", minimum=MIN_MOTOR_TORQUE_NM)
        _check_positive(self.max_power_w, ("motor", "max_power_w"), "W", minimum=MIN_MOTOR_POWER_W)
        _check_positive(self.max_regen_torque_nm, ("motor", "max_regen_torque_nm"), "N m", allow_zero=True)
        _check_positive(self.max_regen_power_w, ("motor", "max_regen_power_w"), "W", allow_zero=True)


@dataclass(frozen=True, slots=True)
class Battery:
    """Usable capacity (J), initial state of charge (fraction), constant auxiliary load (W)."""

    capacity_j: float
    initial_soc: float
    auxiliary_power_w: float = 0.0

    def __post_init__(self) -> None:
        _check_positive(self.capacity_j, ("battery", "capacity_j"), "J", minimum=MIN_BATTERY_CAPACITY_J)
        if not (math.isfinite(self.initial_soc) and 0 < self.initial_soc <= 1):
            raise ProblemError(f"must be a fraction in (0, 1]; got {self.initial_soc!r}", ("battery", "initial_soc"))
        _check_positive(self.auxiliary_power_w, ("battery", "auxiliary_power_w"), "W", allow_zero=True)


@dataclass(frozen=True, slots=True)
class Chassis:
    """Single-track (bicycle) parameters for path following: lengths in m, yaw inertia in kg m^2,
    cornering stiffness per unit of axle load (1/rad, i.e. N/rad per N of static load)."""

    cg_to_front_axle_m: float
    cg_to_rear_axle_m: float
    yaw_inertia_kgm2: float
    cornering_stiffness_per_load: float

    def __post_init__(self) -> None:
        _check_positive(self.cg_to_front_axle_m, ("chassis", "cg_to_front_axle_m"), "m")
        _check_positive(self.cg_to_rear_axle_m, ("chassis", "cg_to_rear_axle_m"), "m")
        _check_positive(self.yaw_inertia_kgm2, ("chassis", "yaw_inertia_kgm2"), "kg m^2")
        _check_positive(self.cornering_stiffness_per_load, ("chassis", "cornering_stiffness_per_load"), "1/rad")


# --- powertrain protocol -------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class PowertrainResponse:
    """What the powertrain does over each interval (arrays of one length).

    ``torque_nm`` and ``omega_radps`` are the machine side (the motors' total, or the engine's);
    ``brake_force_n >= 0`` is the friction (service) brake at the wheel; ``miss`` marks intervals
    whose demand exceeds the traction envelope (then the torque is the demanded one, flagged, not
    clipped); ``max_torque_nm`` / ``min_torque_nm`` the envelope at that speed.
    ``source_power_w`` is the power drawn from the energy source (W): the electric power for a
    battery (its auxiliary load is the vehicle's, added by the evaluation model), the fuel power
    ``mdot * LHV`` for an engine (its engine-driven auxiliaries included). ``electric_power_w`` is
    0 for a powertrain without an electric machine. The conventional powertrain adds the chosen
    ``gear`` (1-based, 0 standing still) and the ``fuel_rate_kg_per_s``; None for others.
    """

    torque_nm: FloatArray
    omega_radps: FloatArray
    brake_force_n: FloatArray
    loss_w: FloatArray
    electric_power_w: FloatArray
    max_torque_nm: FloatArray
    min_torque_nm: FloatArray
    miss: npt.NDArray[np.bool_]
    source_power_w: FloatArray
    gear: npt.NDArray[np.int64] | None = None
    fuel_rate_kg_per_s: FloatArray | None = None


PowertrainKind = Literal["electric", "conventional"]


@runtime_checkable
class Powertrain(Protocol):
    """From the wheel to the energy source; vectorised over intervals.

    The one place where the drive's physics lives: planners, fits and the evaluation model ask it
    for the traction envelope at a speed, the source power and operating point at a speed and a
    wheel force, and the cost of standing still.
    """

    @property
    def kind(self) -> PowertrainKind:
        """``"electric"`` or ``"conventional"``."""
        ...

    def respond(self, speed_mps: FloatArray, wheel_force_n: FloatArray) -> PowertrainResponse:
        """Source-side response to a wheel force (N) at a mean speed (m/s), per interval; a speed
        of 0 is standing still (no traction)."""
        ...

    def max_wheel_force_n(self, speed_mps: FloatArray) -> FloatArray:
        """Largest traction force (N) the powertrain can put on the road at this speed."""
        ...

    def max_regen_wheel_force_n(self, speed_mps: FloatArray) -> FloatArray:
        """Largest braking force (N, >= 0) it can take back into the energy source at this speed
        (0 for an engine: fuel is never recovered)."""
        ...

    def standstill_power_w(self) -> float:
        """Source power (W) while standing still, besides the vehicle's battery-side auxiliaries
        (0 for an electric drive; the idling engine's fuel power, or 0 with stop-start)."""
        ...


@dataclass(frozen=True, slots=True)
class ElectricPowertrain:
    """One fixed gear between ``motor.count`` identical motors and the wheels."""

    driveline: Driveline
    motor: Motor

    @property
    def kind(self) -> PowertrainKind:
        return "electric"

    def standstill_power_w(self) -> float:
        """The motors draw nothing standing still; the battery's auxiliaries are the vehicle's."""
        return 0.0

    def __post_init__(self) -> None:
        # A loss model must not produce negative power on the envelope.
        d, m = self.driveline, self.motor
        v_top = 100.0  # m/s; the envelope is sampled up to 360 km/h
        omega = np.linspace(0.0, v_top * d.gear_ratio / d.wheel_radius_m, 121)
        t_hi = np.minimum(m.max_torque_nm, m.max_power_w / np.maximum(omega, 1e-9))
        t_lo = -np.minimum(m.max_regen_torque_nm, m.max_regen_power_w / np.maximum(omega, 1e-9))
        frac = np.linspace(0.0, 1.0, 21)[:, None]
        torque = t_lo + frac * (t_hi - t_lo)
        loss = m.loss.loss_w(np.broadcast_to(omega, torque.shape), torque)
        if np.any(loss < -1e-9):
            i = np.unravel_index(int(np.argmin(loss)), loss.shape)
            raise ProblemError(
                f"gives a negative loss ({loss[i]:.1f} W) at omega={omega[i[1]]:.1f} rad/s, "
                f"T={torque[i]:.1f} N m inside the motor envelope; losses must be >= 0 W",
                ("motor", "loss"),
            )
        if isinstance(m.loss, MapLoss):
            v_cover = m.loss.speed_radps[-1] * d.wheel_radius_m / d.gear_ratio
            if m.loss.torque_nm[0] > -m.max_regen_torque_nm + 1e-9 or m.loss.torque_nm[-1] < m.max_torque_nm - 1e-9:
                raise ProblemError(
                    f"torque_nm spans [{m.loss.torque_nm[0]:g}, {m.loss.torque_nm[-1]:g}] N m but the "
                    f"envelope needs [{-m.max_regen_torque_nm:g}, {m.max_torque_nm:g}] N m",
                    ("motor", "loss", "torque_nm"),
                )
            if v_cover < 5.0:
                raise ProblemError(
                    f"speed_radps ends at {m.loss.speed_radps[-1]:g} rad/s, i.e. {v_cover:.2f} m/s "
                    f"({v_cover * 3.6:.1f} km/h); the map must cover the vehicle's speed range",
                    ("motor", "loss", "speed_radps"),
                )

    def omega_radps(self, speed_mps: FloatArray) -> FloatArray:
        """Motor speed (rad/s) at a vehicle speed (m/s)."""
        return np.asarray(speed_mps, dtype=float) * (self.driveline.gear_ratio / self.driveline.wheel_radius_m)

    def torque_limits_nm(self, omega_radps: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Total envelope ``(T_max, T_min)`` (N m) at motor speed ``omega`` (rad/s)."""
        m = self.motor
        w = np.maximum(np.asarray(omega_radps, dtype=float), 1e-12)
        t_max = m.count * np.minimum(m.max_torque_nm, m.max_power_w / w)
        t_min = -m.count * np.minimum(m.max_regen_torque_nm, m.max_regen_power_w / w)
        return t_max, t_min

    def respond(self, speed_mps: FloatArray, wheel_force_n: FloatArray) -> PowertrainResponse:
        d, m = self.driveline, self.motor
        v = np.asarray(speed_mps, dtype=float)
        f_w = np.asarray(wheel_force_n, dtype=float)
        omega = self.omega_radps(v)
        scale = d.wheel_radius_m / d.gear_ratio
        t_req = np.where(f_w >= 0, f_w * scale / d.efficiency, f_w * scale * d.efficiency)
        t_max, t_min = self.torque_limits_nm(omega)
        miss = t_req > t_max * (1 + 1e-9) + 1e-9
        torque = np.maximum(t_req, t_min)
        brake = (torque - t_req) / (scale * d.efficiency)  # >= 0 only where regen saturates
        moving = v > 0
        loss = np.where(moving, m.count * m.loss.loss_w(omega, torque / m.count), 0.0)
        p_elec = np.where(moving, omega * torque, 0.0) + loss
        return PowertrainResponse(
            torque_nm=torque,
            omega_radps=omega,
            brake_force_n=brake,
            loss_w=loss,
            electric_power_w=p_elec,
            max_torque_nm=t_max,
            min_torque_nm=t_min,
            miss=miss,
            source_power_w=p_elec,
        )

    def max_wheel_force_n(self, speed_mps: FloatArray) -> FloatArray:
        d = self.driveline
        t_max, _ = self.torque_limits_nm(self.omega_radps(speed_mps))
        return np.asarray(t_max * d.gear_ratio * d.efficiency / d.wheel_radius_m, dtype=float)

    def max_regen_wheel_force_n(self, speed_mps: FloatArray) -> FloatArray:
        d = self.driveline
        _, t_min = self.torque_limits_nm(self.omega_radps(speed_mps))
        return np.asarray(-t_min * d.gear_ratio / (d.wheel_radius_m * d.efficiency), dtype=float)


# --- the vehicle ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Vehicle:
    """A vehicle as every planner and the evaluation model read it (SI units).

    ``powertrain`` is an :class:`ElectricPowertrain` (then ``battery`` is required) or a
    :class:`~solvers.powertrain.conventional.ConventionalPowertrain` (no battery: the fuel tank is
    not modelled as a state).
    """

    mass_kg: float
    rotating_mass_kg: float
    road_load: RoadLoad
    powertrain: Powertrain
    battery: Battery | None = None
    name: str = "vehicle"
    chassis: Chassis | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass_kg) and 50 <= self.mass_kg <= 100_000):
            raise ProblemError(f"must be between 50 and 100000 kg; got {self.mass_kg!r}", ("mass_kg",))
        if not (math.isfinite(self.rotating_mass_kg) and 0 <= self.rotating_mass_kg <= 0.5 * self.mass_kg):
            raise ProblemError(
                f"must be between 0 and half the mass ({0.5 * self.mass_kg:g} kg); got {self.rotating_mass_kg!r}",
                ("rotating_mass_kg",),
            )
        if self.powertrain.kind == "electric" and self.battery is None:
            raise ProblemError("is required for an electric powertrain", ("battery",))
        if self.powertrain.kind == "conventional" and self.battery is not None:
            raise ProblemError("a conventional powertrain has no traction battery; leave it out", ("battery",))

    @property
    def is_electric(self) -> bool:
        """True for a battery-electric powertrain."""
        return self.powertrain.kind == "electric"

    @property
    def source_auxiliary_power_w(self) -> float:
        """Auxiliary load the energy source carries besides the powertrain's response (W): the
        battery's auxiliaries; 0 for an engine (its auxiliaries load the engine itself)."""
        return self.battery.auxiliary_power_w if self.battery is not None else 0.0

    @property
    def standstill_power_w(self) -> float:
        """Source power while standing still (W): battery auxiliaries, or the idling engine's fuel power."""
        return self.powertrain.standstill_power_w() + self.source_auxiliary_power_w

    def electric(self, what: str = "this planner") -> tuple[ElectricPowertrain, Battery]:
        """The electric powertrain and battery, or a 422 saying that ``what`` needs an electric vehicle."""
        pt, b = self.powertrain, self.battery
        if not isinstance(pt, ElectricPowertrain) or b is None:
            raise ProblemError(
                f"{what} supports electric vehicles only (its model is fitted to a motor and a battery); "
                f"this vehicle has a {pt.kind} powertrain: use planner 'dp', 'analytical' or 'mpc' (mode "
                f"'long_horizon'), or /v1/simulate",
                ("vehicle", "powertrain"),
            )
        return pt, b

    @property
    def effective_mass_kg(self) -> float:
        """``m + m_rot``: the inertia the acceleration works against (kg)."""
        return self.mass_kg + self.rotating_mass_kg

    def resistance_force_n(
        self, speed_mps: FloatArray, sin_grade: FloatArray | float = 0.0, cos_grade: FloatArray | float = 1.0
    ) -> FloatArray:
        """``f0 cos(theta) + f1 v + f2 v^2 + m g sin(theta)`` (N)."""
        r = self.road_load
        v = np.asarray(speed_mps, dtype=float)
        return np.asarray(
            r.f0_n * np.asarray(cos_grade)
            + v * (r.f1_n_per_mps + r.f2_n_per_mps2 * v)
            + self.mass_kg * GRAVITY_MPS2 * np.asarray(sin_grade),
            dtype=float,
        )
