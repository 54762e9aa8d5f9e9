"""Numbers given as text (command-line options, files): each refusal names the option, what was
given and what is allowed; and how deep a TOML text nests (:func:`toml_depth`), checked before
``tomllib`` parses it."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from .errors import InputError

if TYPE_CHECKING:
    import numpy as np

__all__ = ["parse_vector", "vector_text", "MAX_TOML_DEPTH", "toml_depth", "number_with_unit", "real_option"]

# A number with a unit written after it (``0.3m/s``, ``10 s``, ``1e3Hz``, ``8V``): the unit goes in
# the help text, not in the value.
_WITH_UNIT = re.compile(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-zA-Z%/^*][\w/^*%-]*)\s*")


def number_with_unit(text: str) -> tuple[str, str] | None:
    """``"0.3m/s"`` -> ``("0.3", "m/s")``: a number followed by a unit, or None."""
    match = _WITH_UNIT.fullmatch(text) if isinstance(text, str) else None
    return (match.group(1), match.group(2)) if match else None


def real_option(unit: str = ""):
    """An argparse ``type`` for a number option: ``float``, but ``10s`` is refused with the fix
    (``write 10; the unit is s``) instead of argparse's "invalid float value"."""
    import argparse

    def convert(text: str) -> float:
        try:
            return float(text)
        except ValueError:
            pass
        slip = number_with_unit(text)
        if slip is not None:
            if not unit:
                raise argparse.ArgumentTypeError(f"{text!r}: write {slip[0]}; the value is a plain number (no unit)")
            if slip[1].lower() == unit.lower():
                raise argparse.ArgumentTypeError(f"{text!r}: write {slip[0]}; the unit is {unit}")
            raise argparse.ArgumentTypeError(f"{text!r}: write the number alone, in {unit} (no unit after it)")
        raise argparse.ArgumentTypeError(f"{text!r} is not a number" + (f" (in {unit})" if unit else ""))
    convert.__name__ = "number"
    return convert


def parse_vector(text: str, length: int, name: str) -> np.ndarray:
    """``"a,b,c"`` -> float array of ``length`` entries, or :class:`InputError`."""
    import numpy as np
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"{name} must be {length} comma-separated numbers, got {text!r}") from None
    if len(values) != length:
        raise InputError(f"{name} must have {length} comma-separated numbers, got {len(values)}: {text!r}")
    arr = np.array(values)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite numbers, got {text!r}")
    return arr


def vector_text(value) -> str | None:
    """A vector option as the command line gives it: a text stays, numbers become ``"a,b,c"``
    (so that a vector given from Python is read, checked and refused like the same text)."""
    if value is None or isinstance(value, str):
        return value
    import numpy as np
    return ",".join(repr(float(v)) for v in np.ravel(np.asarray(value, dtype=float)))


# The deepest nesting of TOML arrays and inline tables read: Python's tomllib recurses once per
# level and ended at about 330 levels with a RecursionError (issue 34: 500 deep); no robot,
# schedule, surface or distribution file needs more than 3.
MAX_TOML_DEPTH = 64
_TOML_TOKENS = re.compile(r'"""(?:\\.|[^\\])*?"""|\'\'\'.*?\'\'\'|"(?:\\.|[^"\\\n])*"|\'[^\'\n]*\'|#[^\n]*|[\[\]{}]',
                          re.S)


def toml_depth(text: str) -> int:
    """The deepest nesting of ``[``/``{`` in TOML ``text``, outside strings and comments (a table
    header ``[[a]]`` counts 2)."""
    if text.count("[") + text.count("{") <= MAX_TOML_DEPTH:
        return 0                      # cannot nest deeper: no scan (a CSV schedule has none)
    depth = deepest = 0
    for match in _TOML_TOKENS.finditer(text):
        token = match.group()
        if token in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif token in "]}":
            depth = max(0, depth - 1)
    return deepest
