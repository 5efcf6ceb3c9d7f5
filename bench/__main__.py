"""Run every ``bench/bench_*.py`` module's ``run() -> dict`` and write ``bench/results.json``.

``python -m bench [name ...] [--key value ...]`` runs only the named modules (``evaluate``, ``dp``,
...); each ``--key value`` is passed to every named module's ``run`` as a keyword argument (a
number where it reads as one), e.g. ``python -m bench http --duration_s 40``. The command that
reproduces an entry is stored with it (``_meta.command``).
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


def _merge(out_path: Path, name: str, res: dict[str, object]) -> None:
    """Write one bench's entry, keeping every other entry as the file has it now (another bench
    may have written meanwhile)."""
    latest = json.loads(out_path.read_text()) if out_path.exists() else {}
    latest.setdefault("runs", {})[name] = res
    out_path.write_text(json.dumps(latest, indent=2, sort_keys=True) + "\n")


def _value(text: str) -> object:
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _split_args(argv: list[str]) -> tuple[list[str], dict[str, object]]:
    """Module names and ``--key value`` keyword arguments."""
    names: list[str] = []
    kwargs: dict[str, object] = {}
    it = iter(argv)
    for arg in it:
        if arg.startswith("--"):
            value = next(it, None)
            if value is None:
                raise SystemExit(f"{arg} needs a value")
            kwargs[arg[2:].replace("-", "_")] = _value(value)
        else:
            names.append(arg)
    return names, kwargs


def main(argv: list[str]) -> int:
    names, kwargs = _split_args(argv)
    names = names or sorted(p.stem[len("bench_") :] for p in HERE.glob("bench_*.py"))
    out_path = HERE / "results.json"
    extra = "".join(f" --{k} {v}" for k, v in kwargs.items())
    for name in names:
        mod = importlib.import_module(f"bench.bench_{name}")
        print(f"== {name}", flush=True)
        res = mod.run(**kwargs)
        res["_meta"] = {
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "commit": _commit(),
            "machine": f"{platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}",
            "command": f".venv/bin/python -m bench {name}{extra}" if extra else
            f"make bench  (or: .venv/bin/python -m bench {name})",
        }
        print(json.dumps(res, indent=2), flush=True)
        _merge(out_path, name, res)  # each as it finishes: a later failure loses nothing
        print(f"{name} written to {out_path}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
