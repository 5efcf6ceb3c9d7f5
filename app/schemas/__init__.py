"""Pydantic v2 request and response shapes of the HTTP API (``shared/design/api.md``).

Request classes end in ``Request`` or are parts of one (``*Spec``); response classes end in
``Response`` or are parts of one. Non-SI units (km/h, kWh, %) appear only here and in
``app/convert.py``.
"""
