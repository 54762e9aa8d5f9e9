"""Optional dependencies, each brought by a named extra of the package.

``pip install 'twip-codegen[plot]'`` brings matplotlib (figures, the robot animation, ``twip
report``); ``[parallel]`` brings Dask and tqdm (``twip robustness --workers/--scheduler`` and its
progress bar); ``[identify]`` brings CasADi with IPOPT (``twip identify``).
:func:`require` imports one and, when it is missing, raises
:class:`~twip_codegen.core.errors.MissingExtraError` with a one-line message naming the extra.
"""

from __future__ import annotations

import importlib

from .errors import MissingExtraError

__all__ = ["EXTRAS", "require"]

# Top-level module -> the extra that installs it.
EXTRAS = {"matplotlib": "plot", "dask": "parallel", "distributed": "parallel", "tqdm": "parallel",
          "casadi": "identify"}


def require(module: str, purpose: str):
    """Import ``module`` (e.g. ``"matplotlib.figure"``) or raise :class:`MissingExtraError`.

    Parameters
    ----------
    module : str
        Dotted module name; its top-level package must be a key of :data:`EXTRAS`.
    purpose : str
        What it is needed for, e.g. ``"the report's figures"``.
    """
    top = module.split(".")[0]
    extra = EXTRAS[top]
    try:
        return importlib.import_module(module)
    except ImportError as err:
        if err.name is not None and err.name.split(".")[0] != top:
            raise   # the package is there but broken: its own error says more
        raise MissingExtraError(f"{top} is needed for {purpose} but is not installed: "
                                f"pip install 'twip-codegen[{extra}]'") from None
