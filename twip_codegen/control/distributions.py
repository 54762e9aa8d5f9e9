"""Per-parameter distributions read from a file (``--distribution FILE`` of ``twip design`` and
``twip robustness``): TOML tables ``[key] spread = s`` (uniform in 1 +- s) or ``[key] sigma = s``
(normal, relative).  The robust design takes their box (:func:`.design_box.parameter_box`), the
robustness study draws its robots from them."""

from __future__ import annotations

import tomllib
from pathlib import Path

from ..core.errors import InputError
from ..core.files import read_text

__all__ = ["load_distributions"]


def load_distributions(path: str | Path) -> dict:
    """A TOML file of tables ``[key] spread = s`` or ``[key] sigma = s``."""
    if not Path(path).exists():
        raise InputError(f"distribution file {path} does not exist")
    text = read_text(path, "distribution file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"distribution file {path}: not valid TOML: {err}") from None
    if not all(isinstance(v, dict) for v in data.values()):
        raise InputError(f"distribution file {path}: each parameter must be a table, e.g. [body_mass] spread = 0.2")
    return data
