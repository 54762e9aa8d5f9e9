"""Where the generated tree is, and what its manifest says.

The runtime meets the derivation only here: ``generated/manifest.json`` lists the robot
parameters (key, unit, allowed values), the state, input and disturbance vectors, and a hash of
every generated file.  ``TWIP_GENERATED`` overrides the location.
"""

from __future__ import annotations

import json
import os
from functools import lru_cache
from pathlib import Path

__all__ = ["generated_dir", "manifest", "parameter_specs", "STATE_NAMES", "INPUT_NAMES"]

STATE_NAMES = ("Xr", "Xr_dot", "theta_p", "theta_p_dot", "delta", "delta_dot")
INPUT_NAMES = ("V_L", "V_R")


def generated_dir() -> Path:
    """The ``generated/`` folder (next to the package in a source checkout)."""
    env = os.environ.get("TWIP_GENERATED")
    return Path(env) if env else Path(__file__).resolve().parent.parent / "generated"


@lru_cache(maxsize=None)
def manifest() -> dict:
    """The parsed ``generated/manifest.json``."""
    path = generated_dir() / "manifest.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: run `make derive` to create generated/")
    data = json.loads(path.read_text())
    names = tuple(s["name"] for s in data["state"])
    if names != STATE_NAMES:
        raise RuntimeError(f"generated state order {names} is not the runtime's {STATE_NAMES}")
    return data


def parameter_specs() -> list[dict]:
    """Robot parameters in the order of the generated parameter vector ``p``."""
    return manifest()["parameters"]
