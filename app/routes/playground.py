"""``GET /playground``: a page to try the service in a browser, served from ``app/playground``.

The page is self-contained: its script and style come from this server (no CDN, no library; charts
are SVG drawn by the script), and a Content-Security-Policy of ``'self'`` makes the browser refuse
anything else. Outside ``/v1``: the page itself needs no API key (its calls do, when keys are set).
"""

from __future__ import annotations

from functools import cache
from importlib import resources

from fastapi import APIRouter, Response

from app.problems import ApiProblem

router = APIRouter(tags=["playground"])

_FILES = {"app.js": "text/javascript; charset=utf-8", "style.css": "text/css; charset=utf-8"}
CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; "
       "object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'")
"""Only this server: the page's promise of no external resources, enforced by the browser."""


@cache
def _read(name: str) -> bytes:
    return resources.files("app").joinpath("playground", name).read_bytes()


def _headers() -> dict[str, str]:
    return {"Content-Security-Policy": CSP, "Cache-Control": "no-cache", "X-Content-Type-Options": "nosniff"}


@router.get("/playground", include_in_schema=False)
def playground() -> Response:
    """The page (``?vehicle=compact-ev&cycle=wltc_class3b&planner=analytical`` fills the form and plans on load)."""
    return Response(_read("index.html"), media_type="text/html; charset=utf-8", headers=_headers())


@router.get("/playground/{name}", include_in_schema=False)
def playground_file(name: str) -> Response:
    """The page's script and style sheet."""
    if name not in _FILES:
        raise ApiProblem.of("not-found", f"no playground file {name[:100]!r}")
    return Response(_read(name), media_type=_FILES[name], headers=_headers())
