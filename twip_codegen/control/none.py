"""No control: ``u = 0``."""

from __future__ import annotations

import numpy as np

from .base import ControlLaw, register

__all__ = ["Uncontrolled"]


class Uncontrolled:
    """No control: ``u = 0``."""

    name = "none"
    stable = False
    eigenvalues = np.array([])

    def law(self) -> ControlLaw:
        return ControlLaw()

    def summary(self) -> dict:
        return {"kind": "none"}


register("none", lambda plant, options: Uncontrolled(), "no control (u = 0)", rows={"uncontrolled": {}})
