"""The registry of generated control laws: one :class:`~derive.laws.law.Law` per controller kind.

Each law lives next to its equations in its own module (``smc``, ``ismc``, ``sta``,
``state_feedback``) and is listed once in :data:`LAWS`.  Code generation (``derive/codegen/``),
the C templates, the manifest and through it the runtime's ``ctypes`` structures all iterate over
this list, so adding a law is: its module here and one entry in :data:`LAWS`.  The position in the
list is the law's C kind number (``TWIP_CTRL_<NAME>``).
"""

from __future__ import annotations

from . import ismc, smc, sta, state_feedback

__all__ = ["LAWS"]

LAWS = (state_feedback.NONE, smc.LAW, ismc.LAW, sta.LAW, state_feedback.LINEAR, state_feedback.LQI)
