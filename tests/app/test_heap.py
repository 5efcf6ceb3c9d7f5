"""The start-up heap is frozen out of the collector's full passes (app.heap) once the service is up."""

from __future__ import annotations

import gc
from collections.abc import Callable

from fastapi.testclient import TestClient

from app.heap import freeze_startup_heap
from tests.app.conftest import probe_request, wait_for


def test_freezing_leaves_only_new_objects_to_full_collections() -> None:
    try:
        frozen = freeze_startup_heap()
        assert frozen == gc.get_freeze_count() > 10_000  # pytest's process holds the numerics too
        made = [[i] for i in range(1000)]
        unfrozen = len(gc.get_objects())
        assert unfrozen < frozen and unfrozen >= len(made)
    finally:
        gc.unfreeze()  # pytest's process goes on: its garbage must stay collectable
    assert gc.get_freeze_count() == 0


def test_the_started_service_freezes_its_heap(make_client: Callable[..., TestClient]) -> None:
    try:
        c = make_client(freeze_heap=True, workers=1)
        assert gc.get_freeze_count() > 10_000
        assert wait_for(c, c.post("/v1/jobs", json=probe_request()).json()["id"])["status"] == "succeeded"
    finally:
        gc.unfreeze()
