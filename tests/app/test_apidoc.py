"""``app/apidoc.py`` and the docs it feeds: ``docs/api.md`` is current and complete, the README's
examples are requests the API takes, and nothing in the README or ``docs/`` points outside the
repository (a clone has no ``../shared``)."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

from app.apidoc import API_DOC, render
from app.convert import problem_from_request
from app.convert.limits import DEFAULT_LIMITS, request_cost
from app.problems import PROBLEM_TYPES
from app.schemas.plan import PlanRequest
from app.settings import Settings
from solvers.planners import get_planner

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
OUTSIDE = re.compile(r"\.\./shared|shared/(design|papers|data)|/work/")


def test_api_doc_is_current_and_lists_every_path_setting_and_problem() -> None:
    text = API_DOC.read_text(encoding="utf-8")
    assert render(text) == text, "docs/api.md is stale: run python -m app.apidoc"
    doc = json.loads((ROOT / "openapi" / "openapi.json").read_text(encoding="utf-8"))
    missing = [p for p in doc["paths"] if f"`{p}`" not in text]
    missing += [f"ECOPLAN_{name.upper()}" for name in Settings.model_fields if f"`ECOPLAN_{name.upper()}`" not in text]
    missing += [slug for slug in PROBLEM_TYPES if f"urn:ecoplan:problem:{slug}`" not in text]
    missing += [name for name in doc["components"]["schemas"] if f"#### {name}\n" not in text]
    assert not missing, missing


def test_readme_and_docs_never_point_outside_the_repository() -> None:
    found = []
    for path in [README, *sorted((ROOT / "docs").rglob("*.md"))]:
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if OUTSIDE.search(line):
                found.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not found, "\n".join(found)


def test_readme_states_the_python_version() -> None:
    wanted = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["requires-python"]
    text = README.read_text(encoding="utf-8")
    assert f"`requires-python {wanted}`" in text and re.search(r"Python 3\.\d+", text)


def test_readme_has_a_curl_example_per_planner_and_mode_that_the_api_takes() -> None:
    bodies = re.findall(r"curl -s localhost:8000/v1/plans -H 'Content-Type: application/json' -d '(.*?)'",
                        README.read_text(encoding="utf-8"), re.S)
    seen = set()
    for text in bodies:
        req = PlanRequest.model_validate(json.loads(text))
        seen.add(f"{req.planner}:{req.options.get('mode', '')}" if req.planner == "mpc" else req.planner)
        # Valid through to the planner's own checks and within the default limits (nothing is run).
        request_cost("plan", req, problem_from_request(req), DEFAULT_LIMITS, get_planner)
    assert seen == {"analytical", "dp", "mpc:long_horizon", "mpc:car_following", "mpc:path_following"}
