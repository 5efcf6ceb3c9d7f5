"""The request's vehicle (a preset id or an inline Vehicle) -> :class:`~solvers.vehicle.Vehicle`.

The inline shape is the vehicle file format of ``solvers.vehicle_spec`` (units in the keys: kW,
kWh), so the file reader converts it and names its errors in the API's keys; here they are put
under ``vehicle``.
"""

from __future__ import annotations

import functools

from pydantic import ValidationError

from app.schemas.vehicle import ConventionalVehicleSpec, VehiclePresetSpec, VehicleSpec
from solvers import ProblemError, Vehicle, load_preset, vehicle_from_spec
from solvers.vehicle_spec import resolve_preset

__all__ = ["vehicle_from_ref"]


@functools.lru_cache(maxsize=64)
def _preset(preset_id: str) -> Vehicle:
    # Presets are immutable (frozen dataclasses) and building one from its spec costs ~1 ms a plan.
    # An unknown id is an error at ``vehicle`` (raised by the reader).
    return load_preset(preset_id)


def vehicle_from_ref(ref: str | VehicleSpec | ConventionalVehicleSpec | VehiclePresetSpec) -> Vehicle:
    """A preset id, an inline vehicle (either powertrain) or a preset with overrides to a
    :class:`Vehicle` (errors located under ``vehicle``)."""
    if isinstance(ref, str):
        return _preset(ref)
    try:
        spec = ref.model_dump(exclude_none=True)
        if isinstance(ref, VehiclePresetSpec):
            # The merged vehicle meets the inline schema's bounds (sizes of maps and curves included).
            merged = resolve_preset(spec)
            model = ConventionalVehicleSpec if merged.get("powertrain") == "conventional" else VehicleSpec
            try:
                spec = model.model_validate(merged).model_dump(exclude_none=True)
            except ValidationError as exc:
                first = exc.errors()[0]
                raise ProblemError(f"with the overrides applied: {first['msg']}",
                                   tuple(str(x) for x in first["loc"])) from None
        return vehicle_from_spec(spec)
    except ProblemError as err:
        raise err.prefixed("vehicle") from None
