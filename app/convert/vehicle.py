"""The request's vehicle (a preset id or an inline Vehicle) -> :class:`~solvers.vehicle.Vehicle`.

The inline shape is the vehicle file format of ``solvers.vehicle_spec`` (units in the keys: kW,
kWh), so the file reader converts it and names its errors in the API's keys; here they are put
under ``vehicle``.
"""

from __future__ import annotations

import functools

from app.schemas.vehicle import ConventionalVehicleSpec, VehiclePresetSpec, VehicleSpec
from solvers import ProblemError, Vehicle, load_preset, vehicle_from_spec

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
        return vehicle_from_spec(ref.model_dump(exclude_none=True))
    except ProblemError as err:
        raise err.prefixed("vehicle") from None
