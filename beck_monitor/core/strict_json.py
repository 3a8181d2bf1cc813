"""Strict JSON (RFC 8259) for every answer the package prints or serves.

Python's ``json`` writes ``NaN`` and ``Infinity``, which strict parsers reject. Here a value
that is not finite becomes ``null`` and the key beside it, ``<key>_reason``, says why: the
producer's own reason when it put one there, otherwise what the number was (``infinite``,
``-infinite``, ``not a number``). Inside a list, where nothing can stand beside a value, the
list's key gets the reason.
"""

from __future__ import annotations

import json
import math
from typing import Any

REASON_SUFFIX = '_reason'


def _describe(value: float) -> str:
    if math.isnan(value):
        return 'not a number'
    return 'infinite' if value > 0 else '-infinite'


def _not_finite(value: Any) -> bool:
    return isinstance(value, float) and not math.isfinite(value)


def _clean(value: Any) -> tuple[Any, str | None]:
    """Return ``value`` with non-finite floats replaced by None, and the first reason found."""
    if _not_finite(value):
        return None, _describe(value)
    if isinstance(value, dict):
        return strict(value), None
    if isinstance(value, (list, tuple)):
        cleaned, reason = [], None
        for item in value:
            item, why = _clean(item)
            cleaned.append(item)
            reason = reason or why
        return cleaned, reason
    return value, None


def strict(mapping: dict[str, Any]) -> dict[str, Any]:
    """Return a copy of ``mapping`` with every non-finite float replaced by None plus a reason."""
    result: dict[str, Any] = {}
    for key, value in mapping.items():
        cleaned, reason = _clean(value)
        result[key] = cleaned
        name = f'{key}{REASON_SUFFIX}'
        if reason is not None and name not in mapping:
            result[name] = reason
    return result


def dumps(value: Any) -> str:
    """Serialise ``value`` as strict JSON (see the module docstring); never writes NaN tokens."""
    cleaned, _ = _clean(value)
    return json.dumps(cleaned, allow_nan=False)
