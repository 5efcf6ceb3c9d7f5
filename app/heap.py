"""The start-up heap, frozen out of the garbage collector's full passes.

An API process or a worker holds some 160,000-240,000 objects once the numerics are imported
(NumPy, SciPy, Numba, CasADi, the planners' tables). A full (generation 2) collection walks all
of them: 115 ms in a worker and 170 ms in the API process on this machine, a pause of the event
loop or of the task in hand that arrives every few thousand requests (the likely cause of the
mixed load's occasional p99 above 100 ms).
:func:`freeze_startup_heap`, called once start-up is done, moves every object alive then to the
permanent generation (:func:`gc.freeze`): later full passes walk only what was made since
(7 ms at most, measured). Frozen objects are still freed by reference counting; only cycles among
them are never collected, so start-up garbage is collected first.
"""

from __future__ import annotations

import gc

__all__ = ["freeze_startup_heap"]


def freeze_startup_heap() -> int:
    """Collect start-up garbage, then freeze every live object; returns how many are frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()
