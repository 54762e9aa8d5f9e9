"""Strict JSON for every output of the toolkit: inf and NaN become ``null``, complex numbers
``[re, im]``, numpy arrays and scalars plain lists and numbers (each command says what a ``null``
means in its status)."""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["json_safe", "dumps"]


def json_safe(value):
    """Replace inf/NaN by None and complex numbers by [re, im], recursively (strict JSON)."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, complex):
        return [json_safe(value.real), json_safe(value.imag)]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def dumps(data, **kwargs) -> str:
    """:func:`json.dumps` of :func:`json_safe` ``(data)`` (strict: no inf or NaN is left to write)."""
    return json.dumps(json_safe(data), allow_nan=False, **kwargs)
