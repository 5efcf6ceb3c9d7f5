"""``GET /playground``: the page and its files, and the page in a real headless Chromium.

The browser tests start the service (``live_server``) and let Debian's ``chromium`` load the page with
``--dump-dom``: the page fills its form from the query string, plans on load, draws the profile and
the summary (the same numbers as the API's), shows a bad request's problem readably, and loads nothing
from anywhere but the server. Without ``chromium`` they fail, saying how to install it.
"""

from __future__ import annotations

import html
import re
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from app.live import live_server
from tests.app.conftest import PROBE

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
INSTALL = "install Debian's chromium: sudo apt-get install -y chromium (.ci/run does it when it is missing)"


def test_page_and_files_are_served_with_a_self_only_policy(client: TestClient) -> None:
    page = client.get("/playground")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert "default-src 'self'" in page.headers["content-security-policy"]
    for name, kind in (("app.js", "javascript"), ("style.css", "css")):
        r = client.get(f"/playground/{name}")
        assert r.status_code == 200 and kind in r.headers["content-type"]
    assert client.get("/playground/secrets.txt").status_code == 404
    # Every resource the page names is on this server (relative URLs only).
    for url in re.findall(r'(?:src|href)="([^"]+)"', page.text):
        assert url.startswith("/"), url


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    data = tmp_path_factory.mktemp("live")
    env = {"ECOPLAN_DATA_DIR": str(data), "ECOPLAN_WORKERS": "1", "ECOPLAN_LOG_LEVEL": "warning",
           "ECOPLAN_PLANNER_MODULES": PROBE}
    with live_server(env) as (url, _):
        yield url


def _dom(url: str, tmp: Path, budget_ms: int = 60_000) -> str:
    if CHROMIUM is None:
        pytest.fail(f"the browser tests need chromium: {INSTALL}")
    out = subprocess.run(
        [CHROMIUM, "--headless", "--disable-gpu", "--no-sandbox", "--no-first-run", "--disable-extensions",
         "--disable-background-networking", f"--user-data-dir={tmp}", f"--virtual-time-budget={budget_ms}",
         "--dump-dom", url],
        capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def _value(dom: str, element_id: str) -> float:
    m = re.search(rf'id="{element_id}"[^>]*data-value="([^"]*)"', dom) or re.search(
        rf'data-value="([^"]*)"[^>]*id="{element_id}"', dom)
    assert m, f"no #{element_id} in the page"
    return float(m.group(1))


def test_query_string_plans_on_load_and_draws(server: str, tmp_path: Path) -> None:
    dom = _dom(f"{server}/playground?vehicle=compact-ev&cycle=wltc_class3b&planner=analytical", tmp_path)
    assert 'data-state="done"' in dom, dom[-3000:]
    speed = re.search(r'<div id="speed-chart">(.*?)</div>', dom, re.S)
    assert speed and "<svg" in speed.group(1) and speed.group(1).count('class="series"') == 3
    for chart in ("elevation-chart", "power-chart", "soc-chart"):
        assert re.search(rf'<div id="{chart}"><svg', dom), chart
    # The summary shows the API's numbers for the same request.
    api = httpx.post(f"{server}/v1/plans", json={"vehicle": "compact-ev", "route": {"cycle": "wltc_class3b"},
                                                 "planner": "analytical", "output_step_m": 10}, timeout=60).json()
    assert _value(dom, "summary-energy") == pytest.approx(api["summary"]["energy_kwh"], rel=1e-9)
    assert _value(dom, "summary-time") == pytest.approx(api["summary"]["trip_time_s"], rel=1e-9)
    assert _value(dom, "summary-saving") == pytest.approx(api["summary"]["baseline"]["savings_pct"], rel=1e-9)
    # Nothing from outside the server: every src/href in the rendered page is relative.
    for url in re.findall(r'(?:src|href)="([^"]+)"', dom):
        assert url.startswith("/"), url


def test_bad_route_shows_the_problem(server: str, tmp_path: Path) -> None:
    dom = _dom(f"{server}/playground?vehicle=compact-ev&segments=800:-50:0&planner=analytical", tmp_path)
    assert 'data-state="error"' in dom
    m = re.search(r'<h2 id="error-title">(.*?)</h2>', dom)
    assert m and "422" in m.group(1)
    api = httpx.post(f"{server}/v1/plans", json={"vehicle": "compact-ev", "planner": "analytical",
                                                 "route": {"segments": [{"length_m": 800, "speed_limit_kmh": -50,
                                                                         "grade_pct": 0}]}}, timeout=60).json()
    assert html.escape(api["title"], quote=False) in m.group(1)
    assert "route.segments.0.speed_limit_kmh" in dom


def test_tradeoff_curve_is_drawn(server: str, tmp_path: Path) -> None:
    dom = _dom(f"{server}/playground?vehicle=compact-ev&segments=900:50:0,1200:80:1&stops=900:10&planner=analytical"
               "&tradeoff=1&points=5", tmp_path)
    assert 'data-state="done"' in dom, dom[-3000:]
    m = re.search(r'<div id="tradeoff-chart" data-points="5"><svg(.*?)</svg>', dom, re.S)
    assert m and m.group(1).count('class="point"') == 6  # five plans and the baseline
