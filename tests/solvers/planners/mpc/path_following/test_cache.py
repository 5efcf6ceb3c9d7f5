"""The compiled-function cache (ocp.compile_function; issue 13, item 7): what it loads is checked
(owner, no group/world write permission, the SHA-256 digest written at compile time) and its size is
capped by evicting the least recently used libraries."""

from __future__ import annotations

import os
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from solvers.errors import PlannerError
from solvers.planners.mpc.path_following.ocp import cache_max_bytes, compile_function, evict, verify_library


def _fn(c: float) -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function("tc_probe", [x], [c * x[0] + x[1] ** 2])


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "casadi"
    monkeypatch.setenv("ECOPLAN_CASADI_CACHE", str(folder))
    return folder


def test_cache_folder_is_private_and_a_digest_is_kept(cache: Path) -> None:
    first = compile_function(_fn(1.0))
    assert first is not None
    assert cache.stat().st_mode & 0o777 == 0o700
    lib = Path(first.library)
    assert verify_library(lib) is None
    assert lib.with_name(lib.name + ".sha256").read_text().strip()


def test_a_tampered_library_is_not_loaded_but_compiled_again(cache: Path) -> None:
    fn = _fn(2.0)
    first = compile_function(fn)
    assert first is not None
    lib = Path(first.library)
    data = bytearray(lib.read_bytes())
    data[-1] ^= 0xFF  # one flipped byte: the digest no longer matches
    swapped = lib.with_name("swapped")
    swapped.write_bytes(bytes(data))
    os.chmod(swapped, 0o755)
    os.replace(swapped, lib)  # a new file (never rewrite a loaded library in place: it is mapped)
    assert "SHA-256" in (verify_library(lib) or "")
    again = compile_function(fn)
    assert again is not None and again.compile_s > 0  # rebuilt, not loaded as it was
    assert verify_library(lib) is None
    assert float(again.function(np.array([1.0, 3.0]))) == pytest.approx(2.0 + 9.0)


def test_writable_or_foreign_libraries_and_folders_are_refused(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fn = _fn(3.0)
    first = compile_function(fn)
    assert first is not None
    lib = Path(first.library)
    os.chmod(lib, 0o777)  # world-writable: anyone could have replaced it
    assert "writable" in (verify_library(lib) or "")
    again = compile_function(fn)  # replaced by a fresh, private build
    assert again is not None and again.compile_s > 0 and lib.stat().st_mode & 0o022 == 0
    # A folder others may write to is not loaded from at all (the virtual machine is used instead).
    os.chmod(cache, 0o777)
    assert compile_function(fn) is None
    os.chmod(cache, 0o700)
    # A library owned by someone else is not ours to trust.
    monkeypatch.setattr(os, "getuid", lambda: os.stat(cache).st_uid + 1)
    assert "owned by uid" in (verify_library(lib) or "")
    assert compile_function(fn) is None


def test_size_cap_evicts_the_least_recently_used(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    libs = []
    for c in (4.0, 5.0, 6.0):
        got = compile_function(_fn(c))
        assert got is not None
        libs.append(Path(got.library))
    size = libs[0].stat().st_size
    # Make the first the most recently used, the second the least.
    now = time.time()
    for lib, age in zip(libs, (0.0, 300.0, 200.0), strict=True):
        os.utime(lib, (now - age, now - age))
    removed = evict(cache, int(2.5 * size))
    assert removed == [libs[1]]
    assert not libs[1].exists() and not libs[1].with_name(libs[1].name + ".sha256").exists()
    assert libs[0].exists() and libs[2].exists()
    # A compile keeps the cache under its cap: with room for one library only the new one stays.
    monkeypatch.setenv("ECOPLAN_CASADI_CACHE_MAX_MB", str(1.2 * size / 2**20))
    new = compile_function(_fn(7.0))
    assert new is not None and [p.name for p in cache.glob("*.so")] == [Path(new.library).name]
    # A leftover compile folder of a killed process goes too.
    stale = cache / "tmpleftover"
    stale.mkdir()
    os.utime(stale, (now - 7200, now - 7200))
    evict(cache, 10**9)
    assert not stale.exists()


def test_cache_cap_setting_is_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ECOPLAN_CASADI_CACHE_MAX_MB", "0")
    with pytest.raises(PlannerError, match="ECOPLAN_CASADI_CACHE_MAX_MB"):
        cache_max_bytes()
    monkeypatch.setenv("ECOPLAN_CASADI_CACHE_MAX_MB", "64")
    assert cache_max_bytes() == 64 * 2**20
