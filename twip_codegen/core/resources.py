"""Memory estimates of the commands, from stated per-value costs measured on this toolkit.

Each estimate is checked against :data:`twip_codegen.core.checks.MEMORY_BUDGET` before the work
starts (:func:`twip_codegen.core.checks.memory`), so that a run that would exhaust the machine is
refused with its figure instead of being killed (or swapping) hours in.

The costs were measured as the peak resident size (``/usr/bin/time -f %M``) of
``twip simulate --controller lqr`` at 1 kHz on x86-64, CPython 3.11:

- :data:`BASE_BYTES`: the interpreter, numpy and the compiled library (``--t-end 1``: 151 MB);
- :data:`ARRAY_BYTES_PER_VALUE`: a value of the result (t, x, u, sigma, ...) without ``--json``
  (``--t-end 200``: 129 bytes per sample of 11 values, 12 per value);
- :data:`JSON_BYTES_PER_VALUE`: with ``--json`` (Python floats, lists and the text at once;
  ``--t-end 50`` to ``200``: 1283 bytes per sample, 117 per value; with ``--v-ref``, 19 values per
  sample, 102 per value).
"""

from __future__ import annotations

__all__ = ["BASE_BYTES", "ARRAY_BYTES_PER_VALUE", "JSON_BYTES_PER_VALUE", "WORKER_BYTES",
           "simulate_values", "simulate_memory"]

BASE_BYTES = 160e6
ARRAY_BYTES_PER_VALUE = 13.0
JSON_BYTES_PER_VALUE = 120.0
# A local Dask worker is a process of its own: an interpreter, numpy, the library and Dask.
WORKER_BYTES = 250e6


def simulate_values(reference: bool = False, model: str = "physics") -> int:
    """Values per sample of ``twip simulate``'s result: t, x (6), u (2), sigma (2); the
    reference ``x_ref`` (6) and ``u_ff`` (2) with commands; the path (x, y) for ``physics-3d``."""
    return 11 + (8 if reference else 0) + (2 if model == "physics-3d" else 0)


def simulate_memory(n_steps: int, json: bool = False, reference: bool = False,
                    model: str = "physics") -> float:
    """Peak bytes of one ``twip simulate`` of ``n_steps`` control periods (the module's costs)."""
    per_value = JSON_BYTES_PER_VALUE if json else ARRAY_BYTES_PER_VALUE
    return BASE_BYTES + (n_steps + 1) * simulate_values(reference, model) * per_value
