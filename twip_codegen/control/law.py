"""What the compiled C controller takes: :class:`ControlLaw` (a generated law's kind, its numbers,
the voltage limit and the control period of its integrators).

Its own module, below the controllers and the robust design: :mod:`twip_codegen.control.smc_design`
simulates laws without importing :mod:`twip_codegen.control`, which builds on it.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..core import checks
from ..core.errors import InputError
from ..model.native import controller_types

__all__ = ["ControlLaw", "kind_info"]


def kind_info(kind: str) -> dict:
    """The manifest's entry for a generated law (its parameters and state size)."""
    _, _, kinds = controller_types()
    if kind not in kinds:
        raise InputError(f"unknown controller kind {kind!r}; the generated laws are {', '.join(kinds)}")
    return kinds[kind][1]


@lru_cache(maxsize=None)
def _shapes(kind: str) -> dict:
    """Parameter name -> (rows, cols) of a generated law, in the manifest's order."""
    return {p["name"]: (p["rows"], p["cols"]) for p in kind_info(kind)["parameters"]}


@dataclass(frozen=True)
class ControlLaw:
    """The numbers the compiled law takes.

    Attributes
    ----------
    kind : str
        A generated law: ``none``, ``smc``, ``ismc``, ``sta``, ``linear``, ``lqi`` (manifest order).
    constants : dict
        Parameter name -> float64 array of the manifest's shape (``C`` (2, 6), ``reaching_gain``
        a float, ...).  Also readable as attributes: ``law.C``.
    u_max : float
        Symmetric voltage limit, V (> 0; inf for none).
    dt : float
        Control period of the law's forward-Euler integrators, s (> 0 for a law with state).
    """

    kind: str = "none"
    constants: dict = field(default_factory=dict)
    u_max: float = math.inf
    dt: float = 0.0

    def __post_init__(self):
        given = dict(self.constants)
        if not isinstance(self.kind, str):
            kind_info(self.kind)             # refuses it: the kinds are names
        wanted = _shapes(self.kind)
        if given.keys() != wanted.keys():
            raise InputError(f"controller kind {self.kind!r} takes constants {sorted(wanted)}, "
                             f"got {sorted(given)}")
        clean = {}
        for name, shape in wanted.items():
            value = given[name]
            if shape == (1, 1) and checks.is_real(value):          # a number: no array needed
                value = float(value)
                if not math.isfinite(value):
                    raise InputError(f"{self.kind} constant {name} must be finite, got {value}")
                clean[name] = value
                continue
            arr = np.array(value, dtype=float)
            if arr.size != shape[0] * shape[1]:
                raise InputError(f"{self.kind} constant {name} must have {shape[0]}x{shape[1]} entries, "
                                 f"got shape {arr.shape}")
            if not checks.all_finite(arr):
                raise InputError(f"{self.kind} constant {name} must be finite, got {arr.tolist()}")
            if shape == (1, 1):
                clean[name] = float(arr.reshape(-1)[0])
            else:
                clean[name] = arr.reshape(shape if shape[1] > 1 else (-1,))
        object.__setattr__(self, "constants", clean)
        object.__setattr__(self, "u_max", checks.voltage_limit(self.u_max))
        dt = float(self.dt)
        if self.state_size and not (math.isfinite(dt) and dt > 0):
            raise InputError(f"controller kind {self.kind!r} integrates its state: its control period "
                             f"dt = {self.dt} s must be a positive finite number")
        object.__setattr__(self, "dt", dt if math.isfinite(dt) else 0.0)

    def __getattr__(self, name):
        constants = self.__dict__.get("constants")
        if constants is not None and name in constants:
            return constants[name]
        raise AttributeError(name)

    @property
    def state_size(self) -> int:
        """Entries of the law's internal state (integrators)."""
        return kind_info(self.kind)["state"]

    def law(self) -> "ControlLaw":
        """A law is its own controller: it can be passed to :func:`~twip_codegen.sim.simulate` directly."""
        return self

    def to_struct(self, into=None):
        """The ctypes mirror of the generated ``twip_controller`` holding this law: ``into`` (a
        zeroed ``Controller``, e.g. an element of a ctypes array, filled in place) or a new one."""
        controller, _, kinds = controller_types()
        c = controller() if into is None else into
        c.kind, c.u_max, c.dt = kinds[self.kind][0], self.u_max, self.dt
        if self.constants:
            # The law's constants are contiguous doubles in the manifest's order (controller_types):
            # written as they are now through one float64 view of the struct's law.
            sizes, total = _sizes(self.kind)
            packed, at = np.frombuffer(c.law, dtype=np.float64, count=total), 0
            for name, size in sizes:
                value = self.constants[name]
                if isinstance(value, float):
                    packed[at] = value
                else:
                    arr = np.asarray(value, dtype=float)       # as __post_init__ made it
                    if arr.size != size:
                        raise InputError(f"{self.kind} constant {name} has {arr.size} entries, the law "
                                         f"takes {size}")
                    packed[at:at + size] = arr.reshape(-1)
                at += size
        return c


@lru_cache(maxsize=None)
def _sizes(kind: str) -> tuple:
    """``((name, entries), ...), total``: a law's constants in the order of its struct's members,
    checked against the ctypes mirror (contiguous doubles from the start of the law union)."""
    member = dict(controller_types()[0]._fields_)["law"]
    member = dict(member._fields_)[kind]
    sizes, at = [], 0
    for name, ctype in member._fields_:
        field = getattr(member, name)
        size = ctypes.sizeof(ctype) // ctypes.sizeof(ctypes.c_double)
        if field.offset != at * ctypes.sizeof(ctypes.c_double) or ctypes.sizeof(ctype) % ctypes.sizeof(ctypes.c_double):
            raise RuntimeError(f"internal: the {kind} constants are not contiguous doubles")
        sizes.append((name, size))
        at += size
    if [n for n, _ in sizes] != list(_shapes(kind)):
        raise RuntimeError(f"internal: the {kind} struct's members are not the manifest's constants")
    return tuple(sizes), at
