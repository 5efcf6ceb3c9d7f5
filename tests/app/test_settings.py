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


SECRET = "s3cret-key-material-0042"


@pytest.mark.parametrize("keys", [f"tenant-a:{SECRET},no-colon-{SECRET}", f"tenant-a:{SECRET},tenant-b:{SECRET}",
                                  f"tenant-a:{SECRET},tenant-b:short"])
def test_settings_errors_never_show_api_keys(keys: str, tmp_path: Path) -> None:
    import subprocess
    import sys

    from tests.app.conftest import ROOT

    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "ECOPLAN_DATA_DIR": str(tmp_path),
           "ECOPLAN_API_KEYS": keys, "ECOPLAN_ENVIRONMENT": "production"}
    out = subprocess.run([sys.executable, "-m", "app.cli", "serve", "--port", "1"], capture_output=True, text=True,
                         cwd=ROOT, env=env, timeout=60)
    assert out.returncode == 2, out
    assert "ECOPLAN_API_KEYS" in out.stderr and "Traceback" not in out.stderr
    assert SECRET not in out.stderr and SECRET not in out.stdout and "short" not in out.stderr.split("tenant")[0]
    with pytest.raises(ValidationError) as info:
        Settings(api_keys=keys)
    from app.settings import settings_error_text

    assert SECRET not in settings_error_text(info.value)
    assert SECRET not in repr(Settings(api_keys=f"tenant-a:{SECRET}"))


def test_operator_limits_are_validated_and_reach_the_workers() -> None:
    from app.convert import Limits
    from app.jobs import worker_limits

    s = Settings(max_output_nodes=5000, max_memory_mb=512, max_work_seconds=30)
    assert (s.max_output_nodes, s.max_memory_mb, s.max_work_seconds) == (5000, 512.0, 30.0)
    for bad in ({"max_output_nodes": 0}, {"max_memory_mb": 0}, {"max_work_seconds": -1}, {"max_header_bytes": 10},
                {"read_timeout_s": 0}, {"max_result_bytes": 1}):
        with pytest.raises(ValidationError):
            Settings(**bad)
    limits = worker_limits(s)
    assert limits["max_route_points"] == s.max_route_points
    Limits(**limits)  # what the workers build from the payload
    # ``max_output_nodes`` is passed once app.convert's Limits takes it.
    assert ("max_output_nodes" in limits) == ("max_output_nodes" in Limits.__dataclass_fields__)


def test_cost_class_split_defaults_to_one_fast_worker_of_two_or_more(tmp_path: Path) -> None:
    from app.main import make_executor

    assert Settings(workers=2).resolved_fast_workers == 1
    assert Settings(workers=8).resolved_fast_workers == 1
    assert Settings(workers=1).resolved_fast_workers == 0  # the one worker must take slow work too
    assert Settings(workers=4, fast_workers=2).resolved_fast_workers == 2
    with pytest.raises(ValidationError):
        Settings(fast_max_s=-1)
    pool = make_executor(Settings(workers=2, fast_workers_take_slow=True, fast_max_s=0.5, data_dir=tmp_path))
    assert (pool.fast_workers, pool.fast_workers_take_slow, pool.fast_max_s) == (1, True, 0.5)  # type: ignore[attr-defined]
