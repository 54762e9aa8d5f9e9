"""Identification of a robot from logs of its balancer (``twip identify``, ``docs/identify.md``).

- :mod:`.log`: the log's format (one row per ``balance_control`` call), its checks, its writer;
- :mod:`.model`: the ``physics`` model as a CasADi expression with the parameters symbolic;
- :mod:`.compiled`: its RK4 map and Jacobians compiled once (cached);
- :mod:`.estimate`: the multiple-shooting fit (IPOPT) and the reduced sensitivity;
- :mod:`.pipeline`: identifiability, the fit, the Fisher information, the held-out fit;
- :mod:`.holdout`: the balancer's replay and the closed-loop fit on a held-out log;
- :mod:`.robot_file`: the identified robot file and its uncertainty (a ``--distribution`` file);
- :mod:`.sampler`: random physically consistent robots near a base robot.
"""

from .log import LOG_COLUMNS, BalancerLog, LogError, read_log, write_log

# CasADi (the extra ``identify``) is imported on use: the log's reader and writer need only numpy
# (``twip simulate --log-out``).
_LAZY = {"identify": "pipeline", "Identification": "pipeline"}


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        from ..core.extras import require
        require("casadi", "twip identify (the grey-box fit)")
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["identify", "Identification", "read_log", "write_log", "BalancerLog", "LogError", "LOG_COLUMNS"]
