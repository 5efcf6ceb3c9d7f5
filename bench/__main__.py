"""Run every ``bench/bench_*.py`` module's ``run() -> dict`` and write ``bench/results.json``.

``python -m bench [name ...]`` runs only the named modules (``evaluate``, ``dp``, ...).
"""

from __future__ import annotations

import datetime
import importlib
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True, cwd=HERE
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv: list[str]) -> int:
    names = argv or sorted(p.stem[len("bench_") :] for p in HERE.glob("bench_*.py"))
    out_path = HERE / "results.json"
    results = json.loads(out_path.read_text()) if out_path.exists() else {}
    results.setdefault("runs", {})
    for name in names:
        mod = importlib.import_module(f"bench.bench_{name}")
        print(f"== {name}", flush=True)
        res = mod.run()
        res["_meta"] = {
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "commit": _commit(),
            "machine": f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}",
            "command": f"make bench  (or: .venv/bin/python -m bench {name})",
        }
        results["runs"][name] = res
        print(json.dumps(res, indent=2), flush=True)
    # Re-read before writing: another bench may have finished meanwhile; keep its entries.
    latest = json.loads(out_path.read_text()) if out_path.exists() else {}
    latest.setdefault("runs", {}).update(results["runs"])
    out_path.write_text(json.dumps(latest, indent=2, sort_keys=True) + "\n")
    print(f"written to {out_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
