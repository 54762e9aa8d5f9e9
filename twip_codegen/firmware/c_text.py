"""What the firmware exports write into C, made safe: one function for text, one for numbers.

Every string that reaches generated C (a robot's name, a controller's name, a surface, a sensor
model's name, a path) goes through :func:`c_comment`, and it is only ever written inside a block
comment.  Every number written as a literal goes through :func:`c_float`, which refuses a value
the literal's type cannot hold (``1e300`` as a float is infinite) with an :class:`InputError`
naming the parameter, its value, unit and the range.  ``export.py`` and ``export_nxtosek.py``
both use these two and write no other text of the user's into C.
"""

from __future__ import annotations

import json
import math

from ..core.errors import InputError

__all__ = ["c_comment", "c_float", "FLOAT_MAX"]

#: the largest finite IEEE single (FLT_MAX)
FLOAT_MAX = 3.4028234663852886e38


def c_comment(text) -> str:
    """``text`` safe inside a C block comment and on one line.

    Control and non-ASCII characters become JSON escapes (``\\n``, ``\\u0000``, ``\\u00e9``), so
    no newline can end a ``//`` line or start a preprocessor line (``#error``, ``#define``) and
    no NUL reaches the compiler; ``*/`` and ``/*`` are broken (``*\\/``, ``/\\*``) so the text can
    neither end the comment nor open a nested one; ``??`` becomes ``?\\?`` so no trigraph
    (``??/`` is a backslash under ``-std=c99``) forms; a backslash of the text is written
    ``\\u005c``, so every backslash left starts an escape and none ends the text: no line splice
    continues a ``//`` comment onto the next line.  The original text is
    kept in the bundle's JSON.
    """
    escaped = json.dumps(str(text), ensure_ascii=True)[1:-1].replace("\\\\", "\\u005c")
    while "*/" in escaped or "/*" in escaped:
        escaped = escaped.replace("*/", "*\\/").replace("/*", "/\\*")
    while "??" in escaped:
        escaped = escaped.replace("??", "?\\?")
    return escaped


def c_float(value, precision: str = "float", name: str = "value", unit: str = "1") -> str:
    """A C literal of ``value`` in ``precision`` (``float``: suffix ``f``), exact to repr.

    Infinite values are written as ``INFINITY`` / ``-INFINITY`` only when ``value`` itself is
    infinite (a voltage limit of none); a finite value beyond the type's range, and NaN, are
    refused: ``InputError`` naming ``name``, the value, ``unit`` and the finite range.
    """
    v = float(value)
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    limit = FLOAT_MAX if precision == "float" else 1.7976931348623157e308
    if math.isnan(v) or abs(v) > limit:
        raise InputError(f"{name} = {v:g} {unit} does not fit a C {precision}: it must be finite and "
                         f"within +-{limit:.6g} {unit} (the firmware writes it as a {precision} literal)")
    text = repr(v)
    if "e" not in text and "." not in text:
        text += ".0"
    return text + ("f" if precision == "float" else "")
