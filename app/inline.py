"""What runs on the event loop: work proportional to a request whose JSON body is small.

Parsing and validating a body of at most :data:`INLINE_BYTES` (``app.routes.body``) and checking
the request it holds (conversion and estimate, ``app.jobs``: 0.1-1 ms) run on the loop; a larger
body goes to a thread. A thread hop costs about as much as such small work, and under load its GIL
hand-offs cost more. The size is kept per request in a context variable (each request is a task
of its own), set by the body reader.
"""

from __future__ import annotations

import contextvars

__all__ = ["INLINE_BYTES", "body_is_small", "note_body_bytes"]

INLINE_BYTES = 65_536
"""Bodies up to this size (bytes) are parsed and checked on the loop (a thread hop costs more)."""
_BODY_BYTES: contextvars.ContextVar[int | None] = contextvars.ContextVar("ecoplan_body_bytes", default=None)


def note_body_bytes(n: int) -> None:
    """Record the size (bytes) of the body of the request this task handles."""
    _BODY_BYTES.set(n)


def body_is_small() -> bool:
    """Whether the request this task handles has a JSON body of at most :data:`INLINE_BYTES`."""
    n = _BODY_BYTES.get()
    return n is not None and n <= INLINE_BYTES
