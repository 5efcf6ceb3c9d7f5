"""The generated tables of ``docs/api.md`` (``python -m app.apidoc``; ``--check`` exits 1 when stale).

The prose of ``docs/api.md`` is written by hand; the tables between ``<!-- generated: NAME -->``
and ``<!-- end: NAME -->`` come from the code: the endpoints and schemas from the app's OpenAPI
document, the problem types from :data:`app.problems.PROBLEM_TYPES`, the settings from
:class:`app.settings.Settings`. ``tests/app/test_apidoc.py`` fails when they differ.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
API_DOC = ROOT / "docs" / "api.md"
_METHODS = ("get", "post", "put", "patch", "delete")


def _cell(text: Any) -> str:
    """One table cell: one line, pipes escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _ref_name(ref: str) -> str:
    return ref.rsplit("/", 1)[-1]


def _type(schema: dict[str, Any]) -> str:
    """A JSON schema as a short type: ``number``, ``[PlanRequest](#planrequest)``, ``list of ...``."""
    if "$ref" in schema:
        name = _ref_name(schema["$ref"])
        return f"[{name}](#{name.lower()})"
    for key in ("anyOf", "oneOf"):
        if key in schema:
            parts = [_type(s) for s in schema[key]]
            return " or ".join(dict.fromkeys(parts))
    if "allOf" in schema and len(schema["allOf"]) == 1:
        return _type(schema["allOf"][0])
    kind = schema.get("type")
    if kind == "array":
        return f"list of {_type(schema.get('items', {}))}"
    if kind == "object" and "additionalProperties" in schema and isinstance(schema["additionalProperties"], dict):
        return f"object of {_type(schema['additionalProperties'])}"
    if "enum" in schema:
        return " or ".join(f"`{v}`" for v in schema["enum"])
    if "const" in schema:
        return f"`{schema['const']}`"
    return str(kind or "any")


def _bounds(schema: dict[str, Any]) -> str:
    """``>= 0, <= 300`` from a schema (through anyOf and array items)."""
    out: list[str] = []
    for sub in [schema, *schema.get("anyOf", []), schema.get("items", {})]:
        for key, sign in (("minimum", ">="), ("exclusiveMinimum", ">"), ("maximum", "<="), ("exclusiveMaximum", "<")):
            if key in sub:
                out.append(f"{sign} {sub[key]:g}" if isinstance(sub[key], int | float) else f"{sign} {sub[key]}")
        for key, what in (("minItems", "items >="), ("maxItems", "items <="), ("maxLength", "length <=")):
            if key in sub:
                out.append(f"{what} {sub[key]}")
    return ", ".join(dict.fromkeys(out))


def endpoints(doc: dict[str, Any]) -> str:
    """Every operation: method, path, what it does (its summary line) and every status it documents."""
    rows = ["| method | path | what | statuses |", "|---|---|---|---|"]
    for path, ops in doc["paths"].items():
        for method in _METHODS:
            op = ops.get(method)
            if op is None:
                continue
            what = (op.get("description") or op.get("summary") or "").strip().split("\n\n")[0]
            statuses = ", ".join(sorted(op.get("responses", {})))
            rows.append(f"| `{method.upper()}` | `{path}` | {_cell(what)} | {statuses} |")
    return "\n".join(rows)


def schemas(doc: dict[str, Any]) -> str:
    """A table per component schema: field, type, bounds, default, description (units in the names)."""
    parts: list[str] = []
    for name, schema in sorted(doc["components"]["schemas"].items()):
        parts.append(f"#### {name}\n")
        intro = (schema.get("description") or "").strip()
        if intro:
            parts.append(_cell(intro) + "\n")
        props = schema.get("properties", {})
        if not props:
            parts.append(f"Type: {_type(schema)}.\n")
            continue
        required = set(schema.get("required", []))
        parts.append("| field | type | bounds | default | description |")
        parts.append("|---|---|---|---|---|")
        for field, spec in props.items():
            default = "required" if field in required else (f"`{spec['default']}`" if "default" in spec else "")
            parts.append(f"| `{field}` | {_cell(_type(spec))} | {_cell(_bounds(spec))} | {_cell(default)} | "
                         f"{_cell(spec.get('description', ''))} |")
        parts.append("")
    return "\n".join(parts).rstrip()


def problems() -> str:
    """Every problem type: its URN, HTTP status and title."""
    from app.problems import PROBLEM_TYPES

    rows = ["| type | status | title |", "|---|---|---|"]
    rows += [f"| `urn:ecoplan:problem:{slug}` | {code} | {_cell(title)} |"
             for slug, (code, title) in PROBLEM_TYPES.items()]
    return "\n".join(rows)


def settings() -> str:
    """Every ``ECOPLAN_*`` setting: its default and what it does."""
    from app.settings import Settings

    rows = ["| variable | default | what |", "|---|---|---|"]
    for name, info in Settings.model_fields.items():
        if info.default_factory is not None:
            default = "(computed)"
        elif info.default is None or str(info.default) == "":
            default = "(none)"
        elif name == "api_keys":
            default = "(empty)"
        else:
            default = f"`{info.default}`"
        rows.append(f"| `ECOPLAN_{name.upper()}` | {default} | {_cell(info.description or '')} |")
    return "\n".join(rows)


def blocks() -> dict[str, Callable[[], str]]:
    """The generated blocks of ``docs/api.md`` by name."""
    from app.openapi import document

    doc: dict[str, Any] = {}

    def openapi() -> dict[str, Any]:
        if not doc:
            doc.update(document())
        return doc

    return {"endpoints": lambda: endpoints(openapi()), "schemas": lambda: schemas(openapi()),
            "problems": problems, "settings": settings}


def render(text: str) -> str:
    """``text`` with every generated block filled in from the code."""
    for name, make in blocks().items():
        pattern = re.compile(rf"(<!-- generated: {name} -->\n)(?:.*?\n)?(<!-- end: {name} -->)", re.S)
        if not pattern.search(text):
            raise ValueError(f"{API_DOC} has no block {name!r}")
        body = make()

        def fill(m: re.Match[str], body: str = body) -> str:
            return m.group(1) + body + "\n" + m.group(2)

        text = pattern.sub(fill, text)
    return text


def main(argv: list[str]) -> int:
    current = API_DOC.read_text(encoding="utf-8")
    text = render(current)
    if "--check" in argv:
        if current != text:
            print(f"{API_DOC} is stale: run python -m app.apidoc", file=sys.stderr)
            return 1
        return 0
    API_DOC.write_text(text, encoding="utf-8")
    print(f"wrote {API_DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
