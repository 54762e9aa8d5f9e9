"""Controllers as an open set: the :class:`~.base.Controller` protocol, the compiled
:class:`~.base.ControlLaw`, the registry, and one module per law.

Registration order is table order (report columns, robustness rows, CLI choices).  To add a
controller: its law in ``derive/`` (and ``make derive``), its class in a module here that calls
:func:`~.base.register`, an import below, and its tests.
"""

from __future__ import annotations

# Registration order is table order: keep these imports in this order.
# isort: off
from . import none  # noqa: F401
from . import smc  # noqa: F401
from . import lqr  # noqa: F401
from . import ismc  # noqa: F401
from . import sta  # noqa: F401
from . import nxtosek  # noqa: F401
# isort: on
from .base import (
    ControlLaw,
    Controller,
    DesignOptions,
    Registration,
    build,
    build_row,
    comparison_rows,
    controller_names,
    register,
    registered,
    unregister,
)
from .ismc import IntegralSlidingMode
from .lqr import LQI, LQR, InnerLinear
from .none import Uncontrolled
from .smc import SlidingMode, sliding_eigenvalues
from .sta import SuperTwisting

__all__ = ["Controller", "ControlLaw", "DesignOptions", "Registration", "register", "unregister",
           "registered", "controller_names", "comparison_rows", "build", "build_row",
           "SlidingMode", "sliding_eigenvalues", "IntegralSlidingMode", "SuperTwisting", "LQR", "LQI", "InnerLinear",
           "Uncontrolled"]
