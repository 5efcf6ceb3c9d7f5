"""The vehicle file format (unit-suffixed keys, as data sheets give them) to and from :class:`Vehicle`.

The library's documented reader of vehicle files: the shipped presets (``data/vehicles/presets.json``,
sources in its README) and users' own files load from here, and the service's inline vehicles share
the shape. Units live in the keys at this boundary (as FASTSim keeps them at its file boundary):
``max_power_kw``, ``max_regen_power_kw`` and ``capacity_kwh`` are the only keys not in SI; they are
checked in their file unit and converted to W and J here, once. Errors name the key path of the
file, e.g. ``motor.max_power_kw``; the :class:`Vehicle` classes themselves speak SI.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from functools import cache
from importlib import resources
from typing import Any

from solvers.errors import ProblemError
from solvers.powertrain import ConventionalPowertrain, Engine, Fuel, FuelMap, FullLoadCurve, Retarder, Transmission
from solvers.vehicle import (
    Battery,
    Chassis,
    Driveline,
    ElectricPowertrain,
    MapLoss,
    Motor,
    PolynomialLoss,
    Powertrain,
    QuadraticLoss,
    RoadLoad,
    Vehicle,
)

__all__ = ["list_presets", "load_preset", "preset_spec", "resolve_preset", "vehicle_from_spec", "vehicle_to_spec"]

_META_KEYS = {"id", "name", "source", "assumed", "notes", "_about"}
J_PER_KWH = 3.6e6
W_PER_KW = 1e3
RADPS_PER_RPM = 2.0 * math.pi / 60.0
KG_PER_S_PER_G_PER_H = 1.0 / 3.6e6


def _section(spec: Mapping[str, Any], key: str, loc: tuple[str, ...], allowed: set[str]) -> Mapping[str, Any]:
    value = spec.get(key)
    if not isinstance(value, Mapping):
        raise ProblemError("is required and must be an object", (*loc, key))
    unknown = set(value) - allowed - _META_KEYS
    if unknown:
        raise ProblemError(f"unknown field(s) {sorted(unknown)}; allowed: {sorted(allowed)}", (*loc, key))
    return value


def _num(spec: Mapping[str, Any], key: str, loc: tuple[str, ...], default: float | None = None) -> float:
    if key not in spec or spec[key] is None:
        if default is not None:
            return default
        raise ProblemError("is required (a number)", (*loc, key))
    value = spec[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ProblemError(f"must be a finite number; got {value!r}", (*loc, key))
    return float(value)


def _file_unit(value: float, loc: tuple[str, ...], unit: str, *, allow_zero: bool = False) -> float:
    """A key in a non-SI file unit (kW, kWh), checked in that unit before it is converted."""
    if not (value >= 0 if allow_zero else value > 0):
        raise ProblemError(f"must be a finite number {'>=' if allow_zero else '>'} 0 {unit}; got {value:g}", loc)
    return value


def _table(value: Any, loc: tuple[str | int, ...], depth: int) -> Any:
    """Nested lists of numbers to nested tuples (depth 1 or 2), checking each entry."""
    if not isinstance(value, list | tuple) or not value:
        raise ProblemError("must be a non-empty list", loc)
    if depth == 1:
        out = []
        for i, x in enumerate(value):
            if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
                raise ProblemError(f"entry {i} must be a finite number; got {x!r}", loc)
            out.append(float(x))
        return tuple(out)
    return tuple(_table(row, (*loc, i), depth - 1) for i, row in enumerate(value))


def _loss(spec: Mapping[str, Any]) -> QuadraticLoss | PolynomialLoss | MapLoss:
    loc = ("motor", "loss")
    kind = spec.get("type")
    if kind == "quadratic":
        allowed = {"type", "k0_w", "k1_w_per_radps", "k2_w_per_radps2", "kt_w_per_nm2"}
    elif kind == "polynomial":
        allowed = {"type", "p"}
    elif kind == "map":
        allowed = {"type", "speed_radps", "torque_nm", "loss_w", "efficiency"}
    else:
        raise ProblemError(f"must be one of 'quadratic', 'polynomial', 'map'; got {kind!r}", (*loc, "type"))
    unknown = set(spec) - allowed
    if unknown:
        raise ProblemError(f"unknown field(s) {sorted(unknown)} for type {kind!r}; allowed: {sorted(allowed)}", loc)
    if kind == "quadratic":
        return QuadraticLoss(
            k0_w=_num(spec, "k0_w", loc, 0.0),
            k1_w_per_radps=_num(spec, "k1_w_per_radps", loc, 0.0),
            k2_w_per_radps2=_num(spec, "k2_w_per_radps2", loc, 0.0),
            kt_w_per_nm2=_num(spec, "kt_w_per_nm2", loc, 0.0),
        )
    if kind == "polynomial":
        return PolynomialLoss(p=_table(spec.get("p"), (*loc, "p"), 2))
    loss = spec.get("loss_w")
    eff = spec.get("efficiency")
    return MapLoss(
        speed_radps=_table(spec.get("speed_radps"), (*loc, "speed_radps"), 1),
        torque_nm=_table(spec.get("torque_nm"), (*loc, "torque_nm"), 1),
        loss_w_table=None if loss is None else _table(loss, (*loc, "loss_w"), 2),
        efficiency_table=None if eff is None else _table(eff, (*loc, "efficiency"), 2),
    )


def vehicle_from_spec(spec: Mapping[str, Any]) -> Vehicle:
    """Build a validated :class:`Vehicle` from the API/file shape (``mass_kg``, ``max_power_kw``, ...).

    Raises :class:`ProblemError` naming the key path and the unit expected.
    """
    if not isinstance(spec, Mapping):
        raise ProblemError("must be an object (a Vehicle) or a preset id", ())
    if "preset" in spec:
        spec = resolve_preset(spec)
    kind = spec.get("powertrain", "electric")
    if kind not in ("electric", "conventional"):
        raise ProblemError(f"must be 'electric' or 'conventional'; got {kind!r}", ("powertrain",))
    common = {"mass_kg", "rotating_mass_kg", "road_load", "chassis", "powertrain"}
    top = common | ({"driveline", "motor", "battery"} if kind == "electric" else {"transmission", "engine", "retarder"})
    unknown = set(spec) - top - _META_KEYS
    if unknown:
        raise ProblemError(f"unknown field(s) {sorted(unknown)} for a {kind} powertrain; allowed: {sorted(top)}", ())
    mass = _num(spec, "mass_kg", ())
    if not (mass > 0):
        raise ProblemError(f"must be > 0 kg; got {mass:g}", ("mass_kg",))
    rl = spec.get("road_load")
    physical = {"rolling_resistance", "drag_coefficient", "frontal_area_m2", "air_density_kg_m3"}
    coast = {"f0_n", "f1_n_per_mps", "f2_n_per_mps2"}
    if isinstance(rl, Mapping) and set(rl) & physical:
        rl = _section(spec, "road_load", (), physical)
        road_load = RoadLoad.physical(
            mass_kg=mass,
            rolling_resistance=_num(rl, "rolling_resistance", ("road_load",)),
            drag_coefficient=_num(rl, "drag_coefficient", ("road_load",)),
            frontal_area_m2=_num(rl, "frontal_area_m2", ("road_load",)),
            air_density_kg_m3=_num(rl, "air_density_kg_m3", ("road_load",), 1.2),
        )
    else:
        rl = _section(spec, "road_load", (), coast)
        road_load = RoadLoad(
            f0_n=_num(rl, "f0_n", ("road_load",)),
            f1_n_per_mps=_num(rl, "f1_n_per_mps", ("road_load",), 0.0),
            f2_n_per_mps2=_num(rl, "f2_n_per_mps2", ("road_load",)),
        )
    powertrain: Powertrain
    battery: Battery | None
    if kind == "conventional":
        powertrain, battery = _conventional(spec), None
    else:
        powertrain, battery = _electric(spec)
    chassis = None
    if spec.get("chassis") is not None:
        ch = _section(
            spec,
            "chassis",
            (),
            {"cg_to_front_axle_m", "cg_to_rear_axle_m", "yaw_inertia_kgm2", "cornering_stiffness_per_load"},
        )
        chassis = Chassis(
            cg_to_front_axle_m=_num(ch, "cg_to_front_axle_m", ("chassis",)),
            cg_to_rear_axle_m=_num(ch, "cg_to_rear_axle_m", ("chassis",)),
            yaw_inertia_kgm2=_num(ch, "yaw_inertia_kgm2", ("chassis",)),
            cornering_stiffness_per_load=_num(ch, "cornering_stiffness_per_load", ("chassis",)),
        )
    name = spec.get("name", spec.get("id", "vehicle"))
    return Vehicle(
        name=str(name),
        mass_kg=mass,
        rotating_mass_kg=_num(spec, "rotating_mass_kg", (), 0.0),
        road_load=road_load,
        powertrain=powertrain,
        battery=battery,
        chassis=chassis,
    )


def _electric(spec: Mapping[str, Any]) -> tuple[ElectricPowertrain, Battery]:
    dl = _section(spec, "driveline", (), {"wheel_radius_m", "gear_ratio", "efficiency"})
    driveline = Driveline(
        wheel_radius_m=_num(dl, "wheel_radius_m", ("driveline",)),
        gear_ratio=_num(dl, "gear_ratio", ("driveline",)),
        efficiency=_num(dl, "efficiency", ("driveline",)),
    )
    mo = _section(
        spec,
        "motor",
        (),
        {"count", "max_torque_nm", "max_power_kw", "max_regen_torque_nm", "max_regen_power_kw", "loss"},
    )
    count = mo.get("count", 1)
    if isinstance(count, bool) or not isinstance(count, int):
        raise ProblemError(f"must be a whole number from 1 to 16; got {count!r}", ("motor", "count"))
    if not isinstance(mo.get("loss"), Mapping):
        raise ProblemError("is required and must be an object with a 'type'", ("motor", "loss"))
    max_torque = _num(mo, "max_torque_nm", ("motor",))
    max_power_kw = _file_unit(_num(mo, "max_power_kw", ("motor",)), ("motor", "max_power_kw"), "kW")
    regen_kw = _num(mo, "max_regen_power_kw", ("motor",), max_power_kw)
    motor = Motor(
        count=count,
        max_torque_nm=max_torque,
        max_power_w=max_power_kw * W_PER_KW,
        max_regen_torque_nm=_num(mo, "max_regen_torque_nm", ("motor",), max_torque),
        max_regen_power_w=_file_unit(regen_kw, ("motor", "max_regen_power_kw"), "kW", allow_zero=True) * W_PER_KW,
        loss=_loss(mo["loss"]),
    )
    ba = _section(spec, "battery", (), {"capacity_kwh", "initial_soc", "auxiliary_power_w"})
    capacity_kwh = _file_unit(_num(ba, "capacity_kwh", ("battery",)), ("battery", "capacity_kwh"), "kWh")
    battery = Battery(
        capacity_j=capacity_kwh * J_PER_KWH,
        initial_soc=_num(ba, "initial_soc", ("battery",), 0.9),
        auxiliary_power_w=_num(ba, "auxiliary_power_w", ("battery",), 0.0),
    )
    return ElectricPowertrain(driveline=driveline, motor=motor), battery


def _list(spec: Mapping[str, Any], key: str, loc: tuple[str, ...]) -> tuple[float, ...]:
    if key not in spec:
        raise ProblemError("is required (a list of numbers)", (*loc, key))
    out: tuple[float, ...] = _table(spec[key], (*loc, key), 1)
    return out


def _conventional(spec: Mapping[str, Any]) -> ConventionalPowertrain:
    """``transmission``, ``engine`` and the optional ``retarder`` of a conventional vehicle (rpm, g/h,
    MJ/kg and kW in the file; SI out)."""
    tr = _section(spec, "transmission", (), {"wheel_radius_m", "final_drive_ratio", "gear_ratios", "efficiency"})
    transmission = Transmission(
        wheel_radius_m=_num(tr, "wheel_radius_m", ("transmission",)),
        final_drive_ratio=_num(tr, "final_drive_ratio", ("transmission",), 1.0),
        gear_ratios=_list(tr, "gear_ratios", ("transmission",)),
        efficiency=_num(tr, "efficiency", ("transmission",)),
    )
    en = _section(spec, "engine", (), {"idle_speed_rpm", "max_speed_rpm", "full_load", "fuel_map", "fuel",
                                       "auxiliary_power_w", "stop_start"})
    loc = ("engine",)
    fl = _section(en, "full_load", loc, {"speed_rpm", "max_torque_nm", "motoring_torque_nm"})
    fm = _section(en, "fuel_map", loc, {"speed_rpm", "torque_nm", "fuel_g_per_h"})
    fu = en.get("fuel", {})
    if not isinstance(fu, Mapping):
        raise ProblemError("must be an object", (*loc, "fuel"))
    unknown = set(fu) - {"name", "lower_heating_value_mj_per_kg", "density_kg_per_l", "co2_kg_per_kg"}
    if unknown:
        raise ProblemError(f"unknown field(s) {sorted(unknown)}", (*loc, "fuel"))
    stop_start = en.get("stop_start", False)
    if not isinstance(stop_start, bool):
        raise ProblemError(f"must be true or false; got {stop_start!r}", (*loc, "stop_start"))
    idle = _file_unit(_num(en, "idle_speed_rpm", loc), (*loc, "idle_speed_rpm"), "rpm")
    fuel_map = FuelMap(
        speed_radps=tuple(x * RADPS_PER_RPM for x in _list(fm, "speed_rpm", (*loc, "fuel_map"))),
        torque_nm=_list(fm, "torque_nm", (*loc, "fuel_map")),
        fuel_kg_per_s=tuple(x * KG_PER_S_PER_G_PER_H for x in _list(fm, "fuel_g_per_h", (*loc, "fuel_map"))),
    )
    engine = Engine(
        idle_speed_radps=idle * RADPS_PER_RPM,
        max_speed_radps=_num(en, "max_speed_rpm", loc) * RADPS_PER_RPM,
        full_load=FullLoadCurve(
            speed_radps=tuple(x * RADPS_PER_RPM for x in _list(fl, "speed_rpm", (*loc, "full_load"))),
            max_torque_nm=_list(fl, "max_torque_nm", (*loc, "full_load")),
            motoring_torque_nm=_list(fl, "motoring_torque_nm", (*loc, "full_load")),
        ),
        fuel_map=fuel_map,
        fuel=Fuel(
            name=str(fu.get("name", "diesel")),
            lower_heating_value_j_per_kg=_num(fu, "lower_heating_value_mj_per_kg", (*loc, "fuel"), 42.7) * 1e6,
            density_kg_per_l=_num(fu, "density_kg_per_l", (*loc, "fuel"), 0.836),
            co2_kg_per_kg=_num(fu, "co2_kg_per_kg", (*loc, "fuel"), 3.13),
        ),
        auxiliary_power_w=_num(en, "auxiliary_power_w", loc, 0.0),
        stop_start=stop_start,
    )
    retarder = None
    if spec.get("retarder") is not None:
        re_ = _section(spec, "retarder", (), {"max_torque_nm", "max_power_kw"})
        retarder = Retarder(
            max_torque_nm=_num(re_, "max_torque_nm", ("retarder",)),
            max_power_w=_file_unit(_num(re_, "max_power_kw", ("retarder",)), ("retarder", "max_power_kw"), "kW",
                                   allow_zero=True) * W_PER_KW,
        )
    return ConventionalPowertrain(transmission=transmission, engine=engine, retarder=retarder)


def resolve_preset(spec: Mapping[str, Any]) -> dict[str, Any]:
    """A preset with overrides, ``{"preset": "diesel-truck-40t", "mass_kg": 32000, ...}``: the preset's
    spec with each given field replacing the preset's (objects merged key by key, lists replaced)."""
    preset_id = spec.get("preset")
    if not isinstance(preset_id, str) or preset_id not in _presets():
        raise ProblemError(f"unknown vehicle preset {preset_id!r}; available: {sorted(_presets())}", ("preset",))
    base = preset_spec(preset_id)
    for key in ("id", "source", "assumed"):
        base.pop(key, None)

    def merge(into: dict[str, Any], over: Mapping[str, Any]) -> None:
        for k, val in over.items():
            if isinstance(val, Mapping) and isinstance(into.get(k), dict) and not _switches_kind(into[k], val):
                merge(into[k], val)
            else:
                into[k] = json.loads(json.dumps(val))

    merge(base, {k: val for k, val in spec.items() if k != "preset"})
    return base


def _switches_kind(old: Mapping[str, Any], new: Mapping[str, Any]) -> bool:
    """An override that changes an object's kind (road load physical <-> coast-down, a loss model's
    type) replaces the object instead of merging into it."""
    if "type" in new and new.get("type") != old.get("type"):
        return True
    physical = {"rolling_resistance", "drag_coefficient", "frontal_area_m2", "air_density_kg_m3"}
    coast = {"f0_n", "f1_n_per_mps", "f2_n_per_mps2"}
    return bool((set(old) & physical and set(new) & coast) or (set(old) & coast and set(new) & physical))


def vehicle_to_spec(vehicle: Vehicle) -> dict[str, Any]:
    """The API/file shape of a vehicle (road load as coast-down coefficients)."""
    pt = vehicle.powertrain
    if isinstance(pt, ConventionalPowertrain):
        return _conventional_to_spec(vehicle, pt)
    pt, battery = vehicle.electric("vehicle_to_spec")
    m = pt.motor
    loss: dict[str, Any]
    if isinstance(m.loss, QuadraticLoss):
        loss = {
            "type": "quadratic",
            "k0_w": m.loss.k0_w,
            "k1_w_per_radps": m.loss.k1_w_per_radps,
            "k2_w_per_radps2": m.loss.k2_w_per_radps2,
            "kt_w_per_nm2": m.loss.kt_w_per_nm2,
        }
    elif isinstance(m.loss, PolynomialLoss):
        loss = {"type": "polynomial", "p": [list(r) for r in m.loss.p]}
    else:
        loss = {"type": "map", "speed_radps": list(m.loss.speed_radps), "torque_nm": list(m.loss.torque_nm)}
        if m.loss.loss_w_table is not None:
            loss["loss_w"] = [list(r) for r in m.loss.loss_w_table]
        else:
            loss["efficiency"] = [list(r) for r in m.loss.efficiency_table or ()]
    out: dict[str, Any] = {
        "name": vehicle.name,
        **_body_to_spec(vehicle),
        "driveline": {
            "wheel_radius_m": pt.driveline.wheel_radius_m,
            "gear_ratio": pt.driveline.gear_ratio,
            "efficiency": pt.driveline.efficiency,
        },
        "motor": {
            "count": m.count,
            "max_torque_nm": m.max_torque_nm,
            "max_power_kw": m.max_power_w / W_PER_KW,
            "max_regen_torque_nm": m.max_regen_torque_nm,
            "max_regen_power_kw": m.max_regen_power_w / W_PER_KW,
            "loss": loss,
        },
        "battery": {
            "capacity_kwh": battery.capacity_j / J_PER_KWH,
            "initial_soc": battery.initial_soc,
            "auxiliary_power_w": battery.auxiliary_power_w,
        },
    }
    _chassis_to_spec(vehicle, out)
    return out


def _conventional_to_spec(vehicle: Vehicle, pt: ConventionalPowertrain) -> dict[str, Any]:
    tr, en = pt.transmission, pt.engine
    fl, fm, fu = en.full_load, en.fuel_map, en.fuel
    out: dict[str, Any] = {
        "name": vehicle.name,
        "powertrain": "conventional",
        **_body_to_spec(vehicle),
        "transmission": {
            "wheel_radius_m": tr.wheel_radius_m,
            "final_drive_ratio": tr.final_drive_ratio,
            "gear_ratios": list(tr.gear_ratios),
            "efficiency": tr.efficiency,
        },
        "engine": {
            "idle_speed_rpm": en.idle_speed_radps / RADPS_PER_RPM,
            "max_speed_rpm": en.max_speed_radps / RADPS_PER_RPM,
            "full_load": {
                "speed_rpm": [x / RADPS_PER_RPM for x in fl.speed_radps],
                "max_torque_nm": list(fl.max_torque_nm),
                "motoring_torque_nm": list(fl.motoring_torque_nm),
            },
            "fuel_map": {
                "speed_rpm": [x / RADPS_PER_RPM for x in fm.speed_radps],
                "torque_nm": list(fm.torque_nm),
                "fuel_g_per_h": [x / KG_PER_S_PER_G_PER_H for x in fm.fuel_kg_per_s],
            },
            "fuel": {
                "name": fu.name,
                "lower_heating_value_mj_per_kg": fu.lower_heating_value_j_per_kg / 1e6,
                "density_kg_per_l": fu.density_kg_per_l,
                "co2_kg_per_kg": fu.co2_kg_per_kg,
            },
            "auxiliary_power_w": en.auxiliary_power_w,
            "stop_start": en.stop_start,
        },
    }
    if pt.retarder is not None:
        out["retarder"] = {"max_torque_nm": pt.retarder.max_torque_nm,
                           "max_power_kw": pt.retarder.max_power_w / W_PER_KW}
    _chassis_to_spec(vehicle, out)
    return out


def _body_to_spec(vehicle: Vehicle) -> dict[str, Any]:
    """Mass and road load, the same for both powertrains."""
    rl = vehicle.road_load
    return {
        "mass_kg": vehicle.mass_kg,
        "rotating_mass_kg": vehicle.rotating_mass_kg,
        "road_load": {"f0_n": rl.f0_n, "f1_n_per_mps": rl.f1_n_per_mps, "f2_n_per_mps2": rl.f2_n_per_mps2},
    }


def _chassis_to_spec(vehicle: Vehicle, out: dict[str, Any]) -> None:
    if vehicle.chassis is not None:
        c = vehicle.chassis
        out["chassis"] = {
            "cg_to_front_axle_m": c.cg_to_front_axle_m,
            "cg_to_rear_axle_m": c.cg_to_rear_axle_m,
            "yaw_inertia_kgm2": c.yaw_inertia_kgm2,
            "cornering_stiffness_per_load": c.cornering_stiffness_per_load,
        }


@cache
def _presets() -> dict[str, dict[str, Any]]:
    text = resources.files("solvers").joinpath("data/vehicles/presets.json").read_text(encoding="utf-8")
    return {p["id"]: p for p in json.loads(text)["presets"]}


def list_presets() -> list[dict[str, Any]]:
    """Id, name, source and the fields marked as assumed, for each shipped preset."""
    return [
        {"id": p["id"], "name": p["name"], "source": p["source"], "assumed": list(p.get("assumed", []))}
        for p in _presets().values()
    ]


def preset_spec(preset_id: str) -> dict[str, Any]:
    """The full spec (API shape, with source notes) of a shipped preset."""
    try:
        spec: dict[str, Any] = json.loads(json.dumps(_presets()[preset_id]))  # a copy callers may change
        return spec
    except KeyError:
        raise ProblemError(
            f"unknown vehicle preset {preset_id!r}; available: {sorted(_presets())}", ("vehicle",)
        ) from None


def load_preset(preset_id: str) -> Vehicle:
    """A shipped preset as a :class:`Vehicle`."""
    return vehicle_from_spec(preset_spec(preset_id))
