"""The ``ecoplan`` command: simulate, list what ships, serve, plan a request file.

``ecoplan simulate --vehicle compact-ev --cycle wltc_class3b [--json]`` prints the summary;
``ecoplan cycles`` / ``ecoplan vehicles`` list the shipped cycles and presets;
``ecoplan serve [--host --port --workers]`` starts the service (uvicorn, SQLite, local pool by
default); ``ecoplan plan REQUEST.json`` (``-``: standard input) plans a PlanRequest in this process.
Exit codes: 0 done, 1 the request was refused (its problem on stderr), 2 the input could not be
read or the settings are invalid.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["main"]

_SUMMARY_ROWS = (
    ("energy_kwh", "energy", "kWh", ".4f"),
    ("energy_wh_per_km", "consumption", "Wh/km", ".1f"),
    ("distance_m", "distance", "m", ".1f"),
    ("trip_time_s", "trip time", "s", ".1f"),
    ("mean_speed_kmh", "mean speed", "km/h", ".2f"),
    ("regen_kwh", "regenerated", "kWh", ".4f"),
    ("friction_brake_kwh", "friction brake", "kWh", ".4f"),
    ("max_accel_mps2", "max acceleration", "m/s^2", ".3f"),
    ("max_decel_mps2", "max deceleration", "m/s^2", ".3f"),
    ("rms_jerk_mps3", "RMS jerk", "m/s^3", ".3f"),
    ("final_soc", "final SOC", "", ".4f"),
)


def _print_summary(summary: dict[str, Any]) -> None:
    for key, label, unit, fmt in _SUMMARY_ROWS:
        value = summary.get(key)
        text = "-" if value is None else format(value, fmt)
        print(f"{label:<18} {text:>12} {unit}")
    base = summary.get("baseline")
    if base:
        print(f"{'baseline energy':<18} {base['energy_kwh']:>12.4f} kWh")
        print(f"{'savings':<18} {base['savings_pct']:>12.2f} %")


def _fail(body: dict[str, Any]) -> int:
    print(json.dumps(body, indent=2), file=sys.stderr)
    return 1


GIL_SWITCH_INTERVAL_S = 0.001  # `ecoplan serve`: see _serve
EXIT_INPUT = 2  # the input could not be read (a missing file, not JSON), or the settings are invalid


def _settings() -> Any:
    """The settings, or a clean message and exit code 2 (values left out: they may hold keys)."""
    from app.settings import SettingsError, get_settings

    try:
        return get_settings()
    except SettingsError as err:
        print(f"ecoplan: {err}", file=sys.stderr)
        raise SystemExit(EXIT_INPUT) from None


def _read_request(source: str) -> Any:
    """The JSON in the file ``source`` (``-``: standard input); exit 2 with a message if unreadable."""
    name = "standard input" if source == "-" else repr(source)
    try:
        text = sys.stdin.read() if source == "-" else Path(source).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        print(f"ecoplan plan: cannot read {name}: {getattr(err, 'strerror', None) or err}", file=sys.stderr)
        raise SystemExit(EXIT_INPUT) from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        print(f"ecoplan plan: {name} is not JSON: {err}", file=sys.stderr)
        raise SystemExit(EXIT_INPUT) from None


def _invalid(err: Any) -> dict[str, Any]:
    """The problem of a Pydantic validation error (as the API answers it)."""
    from app.problems import problem

    return problem("validation", f"{len(err.errors())} invalid field(s)", errors=[
        (tuple(e["loc"]), str(e["msg"]).removeprefix("Value error, ")) for e in err.errors()])


def _simulate(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from app.convert import jsonable, simulate_response
    from app.problems import problem_from_exception
    from app.schemas.plan import SimulateRequest

    route: dict[str, Any] = {"cycle": args.cycle}
    try:
        req = SimulateRequest.model_validate({"vehicle": args.vehicle, "route": route,
                                              "output_step_m": args.output_step_m})
        out = jsonable(simulate_response(req))
    except ValidationError as err:
        return _fail(_invalid(err))
    except Exception as exc:
        return _fail(problem_from_exception(exc, ()))
    if args.json:
        print(json.dumps(out if args.profile else {k: v for k, v in out.items() if k != "profile"}, indent=2))
        return 0
    print(f"{args.vehicle} on {args.cycle}")
    _print_summary(out["summary"])
    if out["trace_miss"]:
        print(f"trace misses: {len(out['trace_misses'])} (the powertrain cannot follow the cycle there)")
        for m in out["trace_misses"][:5]:
            print("  " + m["message"])
    return 0


def _cycles(args: argparse.Namespace) -> int:
    from solvers import cycle_names, load_cycle

    rows: list[dict[str, Any]] = []
    for name in cycle_names():
        f = load_cycle(name).facts()
        rows.append({"id": name, "duration_s": f["duration_s"], "distance_m": f["distance_m"],
                     "max_speed_kmh": f["max_speed_mps"] * 3.6})
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        for r in rows:
            print(f"{r['id']:<22} {r['duration_s']:>7.0f} s {r['distance_m'] / 1000:>8.2f} km  max "
                  f"{r['max_speed_kmh']:.1f} km/h")
    return 0


def _vehicles(args: argparse.Namespace) -> int:
    from solvers import list_presets

    rows = list_presets()
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        for r in rows:
            print(f"{r['id']:<16} {r['name']}")
    return 0


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    # Settings come from the environment; the flags override the matching variables.
    if args.workers is not None:
        os.environ["ECOPLAN_WORKERS"] = str(args.workers)
    if args.port is not None:
        os.environ["ECOPLAN_PORT"] = str(args.port)  # part of the default instance id (job leases)
    from app.http import bounded_protocol
    from app.logs import configure
    from app.settings import get_settings

    get_settings.cache_clear()
    settings = _settings()
    configure(settings.log_level)
    host = args.host or settings.host
    port = args.port or settings.port
    # One server process: the job layer owns its worker pool and resumes jobs at start.
    # uvloop and httptools (pinned): the event loop and HTTP parser in C; uvicorn's pure-Python
    # defaults (asyncio, h11) cost the server process ~0.25 ms more CPU per request (~15 %).
    # httptools with the header-size and header-time bounds it lacks (app/http.py).
    protocol = bounded_protocol(max_header_bytes=settings.max_header_bytes, header_timeout_s=settings.read_timeout_s)
    # The GIL handed over after 1 ms instead of 5: the pool's dispatcher thread (which reads the
    # workers' answers) and the check threads wait less behind a busy event loop (16 clients of fast
    # plans: p99 82-102 -> 58-70 ms with the small requests' checks on the loop, app/jobs.py).
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    uvicorn.run("app.main:app", host=host, port=port, log_config=None, access_log=False, loop="uvloop",
                http=protocol, timeout_keep_alive=max(1, round(settings.keep_alive_s)),
                limit_concurrency=settings.max_connections,
                # A stop waits for the requests in flight (a synchronous plan: up to sync_timeout_s), no longer.
                timeout_graceful_shutdown=round(settings.sync_timeout_s) + 5)
    return 0


def _plan(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from app.jobs import worker_limits
    from app.pool.tasks import run_task_safely
    from app.problems import problem_from_exception
    from app.schemas.plan import PlanRequest

    data = _read_request(args.request)
    try:
        req = PlanRequest.model_validate(data)
    except ValidationError as err:
        return _fail(_invalid(err))
    except Exception as exc:
        return _fail(problem_from_exception(exc, ()))
    s = _settings()
    ok, out = run_task_safely("plan", {"request": req.model_dump(mode="json"), "limits": worker_limits(s),
                                       "planner_modules": s.planner_module_map})
    if not ok:
        return _fail(out)
    if args.output:
        Path(args.output).write_text(json.dumps(out), encoding="utf-8")
    if args.json:
        print(json.dumps(out if args.profile else {k: v for k, v in out.items()
                                                   if k not in ("profile", "baseline_profile")}, indent=2))
    else:
        print(f"{out['planner']}: {out['status']} ({out['solver']['solve_time_ms']:.0f} ms)")
        _print_summary(out["summary"])
        for w in out["warnings"]:
            print(f"warning: {w}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ecoplan", description="Energy-optimal speed profiles for electric vehicles.")
    sub = p.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="drive a reference cycle with a vehicle and print the summary")
    sim.add_argument("--vehicle", default="compact-ev", help="preset id (ecoplan vehicles)")
    sim.add_argument("--cycle", default="wltc_class3b", help="cycle id (ecoplan cycles)")
    sim.add_argument("--output-step-m", type=float, default=10.0, help="profile step (m) for --json --profile")
    sim.add_argument("--json", action="store_true", help="print JSON (the API's SimulateResponse)")
    sim.add_argument("--profile", action="store_true", help="with --json: include the profile")
    sim.set_defaults(func=_simulate)
    cyc = sub.add_parser("cycles", help="list the shipped reference cycles")
    cyc.add_argument("--json", action="store_true")
    cyc.set_defaults(func=_cycles)
    veh = sub.add_parser("vehicles", help="list the shipped vehicle presets")
    veh.add_argument("--json", action="store_true")
    veh.set_defaults(func=_vehicles)
    srv = sub.add_parser("serve", help="run the HTTP service (settings: ECOPLAN_* variables)")
    srv.add_argument("--host", default=None, help="bind address (default ECOPLAN_HOST or 127.0.0.1)")
    srv.add_argument("--port", type=int, default=None, help="port (default ECOPLAN_PORT or 8000)")
    srv.add_argument("--workers", type=int, default=None, help="planner worker processes (default: cores)")
    srv.set_defaults(func=_serve)
    pl = sub.add_parser("plan", help="plan a PlanRequest JSON file in this process")
    pl.add_argument("request", help="path of a PlanRequest JSON file (the body of POST /v1/plans); - reads "
                    "standard input")
    pl.add_argument("--json", action="store_true", help="print the Plan as JSON")
    pl.add_argument("--profile", action="store_true", help="with --json: include the profiles")
    pl.add_argument("-o", "--output", help="also write the full Plan JSON to this file")
    pl.set_defaults(func=_plan)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ecoplan`` console script."""
    args = build_parser().parse_args(argv)
    code: int = args.func(args)
    return code


if __name__ == "__main__":
    sys.exit(main())
