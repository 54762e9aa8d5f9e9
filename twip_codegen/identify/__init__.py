"""Identification of a robot from logs of its balancer (``twip identify``, ``docs/identify.md``).

- :mod:`.log`: the log's format (one row per ``balance_control`` call), its checks, its writer;
- :mod:`.model`: the ``physics`` model as a CasADi expression with the parameters symbolic;
- :mod:`.compiled`: its RK4 map and Jacobians compiled once (cached);
- :mod:`.estimate`: the multiple-shooting fit (IPOPT) and the reduced sensitivity;
- :mod:`.identify`: identifiability, the fit, the Fisher information, the held-out fit;
- :mod:`.holdout`: the balancer's replay and the closed-loop fit on a held-out log;
- :mod:`.robot_file`: the identified robot file and its uncertainty (a ``--distribution`` file);
- :mod:`.sampler`: random physically consistent robots near a base robot.
"""

from .identify import Identification, identify
from .log import LOG_COLUMNS, BalancerLog, LogError, read_log, write_log

__all__ = ["identify", "Identification", "read_log", "write_log", "BalancerLog", "LogError", "LOG_COLUMNS"]
