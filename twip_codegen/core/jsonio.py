"""Strict JSON for every output of the toolkit: inf and NaN become ``null``, complex numbers
``[re, im]``, numpy arrays and scalars plain lists and numbers (each command says what a ``null``
means in its status).

Two writers with the same values (``tests/test_jsonio.py``):

- :func:`dumps`: :func:`json.dumps` of :func:`json_safe`, indented on request; the text of the
  small outputs (``linearize``, ``errata``, manifests...).
- :func:`encode`: orjson, which reads numpy arrays directly (no lists of Python floats in
  between) and writes NaN and inf as ``null`` itself: the time series of ``simulate --json``.
  Measured on this machine for a 10 s run at 1 kHz (10001 samples of t, x, u, sigma; best of 7):
  :func:`dumps` 121 ms, msgspec 0.22 (arrays through ``tolist``) 7.0 ms, orjson 3.13 2.3 ms;
  importing orjson costs 2 ms.  orjson's text is compact (no spaces) and its floats the shortest
  that read back to the same double, as :func:`json.dumps`'s (a float32 number: the shortest
  that reads back to the same float32).
"""

from __future__ import annotations

import json
import math

__all__ = ["json_safe", "dumps", "encode"]


def json_safe(value):
    """Replace inf/NaN by None and complex numbers by [re, im], recursively (strict JSON)."""
    import numpy as np
    return _safe(value, np)


def _safe(value, np):
    if isinstance(value, dict):
        return {k: _safe(v, np) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_safe(v, np) for v in value]
    if isinstance(value, np.ndarray):
        return _safe(value.tolist(), np)
    if isinstance(value, complex):
        return [_safe(value.real, np), _safe(value.imag, np)]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def dumps(data, **kwargs) -> str:
    """:func:`json.dumps` of :func:`json_safe` ``(data)`` (strict: no inf or NaN is left to write)."""
    return json.dumps(json_safe(data), allow_nan=False, **kwargs)


def _default(value):
    """What orjson does not write itself: complex numbers (also in arrays), arrays that are not
    C-contiguous float/int/bool, numpy scalars it does not take: through :func:`json_safe`."""
    import numpy as np
    if isinstance(value, (complex, np.ndarray, np.generic)):
        return json_safe(value)
    raise TypeError(f"{type(value).__name__} is not JSON")


def encode(data) -> bytes:
    """``data`` as strict compact JSON, UTF-8, with orjson (see the module docstring): numpy
    arrays directly, NaN and inf as ``null``, dict keys that are not text as text."""
    import orjson
    return orjson.dumps(data, default=_default, option=orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS)
