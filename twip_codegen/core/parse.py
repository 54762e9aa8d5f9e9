"""Numbers given as text (command-line options, files): each refusal names the option, what was
given and what is allowed."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .errors import InputError

if TYPE_CHECKING:
    import numpy as np

__all__ = ["parse_vector", "vector_text"]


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
