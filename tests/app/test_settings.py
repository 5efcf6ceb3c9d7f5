"""Settings from ``ECOPLAN_*`` variables: parsing, defaults, refusals."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from app.settings import Settings, parse_api_keys


def test_environment_is_read(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ECOPLAN_SYNC_TIMEOUT_S", "12.5")
    monkeypatch.setenv("ECOPLAN_EXECUTOR", "dask://sched:8786")
    monkeypatch.setenv("ECOPLAN_DATABASE_URL", "postgresql://u@h:5432/db")
    s = Settings()
    assert s.sync_timeout_s == 12.5
    assert s.dask_address == "tcp://sched:8786"
    assert s.resolved_database_url == "postgresql+psycopg://u@h:5432/db"


def test_default_database_is_sqlite_in_the_data_dir(tmp_path: Path) -> None:
    s = Settings(data_dir=tmp_path)
    assert s.resolved_database_url == f"sqlite:///{tmp_path.resolve() / 'ecoplan.db'}"
    assert s.dask_address is None


def test_api_keys_from_value_and_file(tmp_path: Path) -> None:
    f = tmp_path / "keys"
    f.write_text("# fleet keys\ntenant-c:key-cccc-3333\n")
    s = Settings(api_keys="tenant-a:key-aaaa-1111, tenant-b:key-bbbb-2222", api_keys_file=f)
    assert s.api_key_map == {"key-aaaa-1111": "tenant-a", "key-bbbb-2222": "tenant-b", "key-cccc-3333": "tenant-c"}


@pytest.mark.parametrize("bad", ["no-colon", "t:short", "a:key-same-1234,b:key-same-1234", ":key-xxxx-1234"])
def test_malformed_api_keys_are_refused(bad: str) -> None:
    with pytest.raises(ValueError):
        parse_api_keys(bad)
    with pytest.raises(ValidationError):
        Settings(api_keys=bad)


def test_unsafe_combinations_are_refused() -> None:
    with pytest.raises(ValidationError, match="production needs"):
        Settings(environment="production")
    Settings(environment="production", api_keys="ops:key-oooo-0000")
    with pytest.raises(ValidationError, match=r"dask://host:port"):
        Settings(executor="threads")
    with pytest.raises(ValidationError):
        Settings(planner_modules="broken")
    assert Settings(planner_modules="x=pkg.mod").planner_module_map == {"x": "pkg.mod"}
