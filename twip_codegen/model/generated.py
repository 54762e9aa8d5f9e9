"""Where the generated tree is, and what its manifest says.

The runtime meets the derivation only here: ``manifest.json`` of the generated tree lists the robot
parameters (key, unit, allowed values), the state, input and disturbance vectors, and a hash of
every generated file.  The tree is looked for, in this order:

1. ``$TWIP_GENERATED``, if set (a tree of your own, e.g. regenerated elsewhere);
2. ``twip_codegen/_generated/`` inside the installed package (a wheel carries the repository's
   ``generated/`` there as package data, found with :mod:`importlib.resources`);
3. ``generated/`` beside the package in a source checkout (the editable install of ``make setup``).
"""

from __future__ import annotations

import json
import os
from functools import lru_cache
from pathlib import Path

from ..core.errors import BuildError

__all__ = ["generated_dir", "manifest", "parameter_specs", "regenerate_hint", "in_checkout", "package_path",
           "STATE_NAMES", "INPUT_NAMES"]

STATE_NAMES = ("Xr", "Xr_dot", "theta_p", "theta_p_dot", "delta", "delta_dot")
INPUT_NAMES = ("V_L", "V_R")

_CHECKOUT = Path(__file__).resolve().parents[2]


def in_checkout() -> bool:
    """True when the package runs from a source checkout (``derive/`` and ``pyproject.toml`` beside it)."""
    return (_CHECKOUT / "derive").is_dir() and (_CHECKOUT / "pyproject.toml").is_file()


def regenerate_hint() -> str:
    """What to do about a missing or altered generated file, for this kind of installation."""
    env = os.environ.get("TWIP_GENERATED")
    if env:
        return (f"regenerate the tree at TWIP_GENERATED={env} (`make derive` in a checkout writes one) "
                "or unset TWIP_GENERATED")
    if in_checkout():
        return "run `make derive` to regenerate generated/"
    return ("the installed twip-codegen package is broken: reinstall it "
            "(pip install --force-reinstall twip-codegen)")


def generated_dir() -> Path:
    """The generated tree (see the module's search order)."""
    env = os.environ.get("TWIP_GENERATED")
    if env:
        if not Path(env).is_dir():
            raise BuildError(f"TWIP_GENERATED={env} is not a folder: point it at a generated tree "
                             "(`make derive` writes one) or unset it")
        return Path(env)
    return _packaged() or _CHECKOUT / "generated"


def package_path(*parts: str) -> Path:
    """A file or folder of the installed package, ``twip_codegen/<parts>``: beside this module for a
    package on disk (a wheel's install, a checkout), else through ``importlib.resources``, which
    (with tempfile, shutil and zipfile) a command on disk then does not import at start-up."""
    if Path(__file__).is_file():
        return Path(__file__).resolve().parents[1].joinpath(*parts)
    from importlib.resources import files
    return Path(str(files("twip_codegen").joinpath(*parts)))


@lru_cache(maxsize=None)
def _packaged() -> Path | None:
    """The wheel's generated tree, or None; looked up once (``importlib.resources.files`` costs
    0.3 ms a call, and a command asks for the tree dozens of times).  A package on disk (a
    wheel's install, a checkout) is read beside this file: ``importlib.resources`` and what it
    imports (tempfile, shutil, zipfile: 8 ms of ``twip robots``' start-up) are loaded only for a
    package that is not on disk."""
    packaged = package_path("_generated")
    return packaged if packaged.is_dir() else None


# What the runtime reads of the manifest: key -> (type, type of each entry or None).
_SHAPE = {"parameters": (list, dict), "state": (list, dict), "input": (list, dict),
          "controllers": (list, dict), "files": (dict, str), "max_controller_state": (int, None)}
_ENTRY_KEYS = {"parameters": ("key", "unit", "minimum", "maximum", "constraint"), "state": ("name",),
               "controllers": ("name", "kind", "parameters")}


@lru_cache(maxsize=None)
def manifest() -> dict:
    """The parsed ``manifest.json`` of the generated tree.

    Raises
    ------
    BuildError
        One line for every way it can be wrong: missing, unreadable, not JSON, a key the runtime
        reads missing or of the wrong type, or a state order other than the runtime's.
    """
    path = generated_dir() / "manifest.json"
    if not path.is_file():
        raise BuildError(f"{path} is missing: {regenerate_hint()}")
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise BuildError(f"{path} cannot be read as JSON ({first}): {regenerate_hint()}") from None
    _check_shape(data, path)
    names = tuple(s["name"] for s in data["state"])
    if names != STATE_NAMES:
        raise BuildError(f"{path}: the generated state order {names} is not the runtime's {STATE_NAMES}: "
                         f"{regenerate_hint()}")
    return data


def _check_shape(data, path: Path) -> None:
    def wrong(what: str) -> BuildError:
        return BuildError(f"{path} is malformed ({what}): {regenerate_hint()}")
    if not isinstance(data, dict):
        raise wrong(f"a JSON {type(data).__name__}, not an object")
    for key, (kind, entry) in _SHAPE.items():
        value = data.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise wrong(f"{key!r} is {'missing' if key not in data else type(value).__name__}, "
                        f"not a {kind.__name__}")
        items = value.values() if isinstance(value, dict) else value if isinstance(value, list) else ()
        if entry is not None and not all(isinstance(v, entry) for v in items):
            raise wrong(f"an entry of {key!r} is not a {entry.__name__}")
        for field in _ENTRY_KEYS.get(key, ()):
            if not all(field in v for v in items):
                raise wrong(f"an entry of {key!r} has no {field!r}")


def parameter_specs() -> list[dict]:
    """Robot parameters in the order of the generated parameter vector ``p``."""
    return manifest()["parameters"]
