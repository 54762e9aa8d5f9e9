"""The simulate and robustness commands (with the LQR and LQI rows) import neither python-control,
matplotlib nor scipy.signal: the chattering filter is the runtime's and the LQR design SciPy's
Riccati solver (``metrics.py``, ``control/lqr.py``)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("control", "matplotlib", "scipy.signal")

PROBE = r"""
import contextlib, io, json, sys
from twip_codegen.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    status = main({argv!r})
print(json.dumps([status, len(out.getvalue()),
                  sorted(m for m in sys.modules if m in {heavy!r} or m.split(".")[0] in {heavy!r})]))
"""


@pytest.mark.parametrize("argv", [
    ["simulate", "--json", "--t-end", "2"],
    ["simulate", "--json", "--t-end", "2", "--controller", "lqi"],
    ["robustness", "--samples", "2", "--spread", "0.2", "--seed", "11", "--json", "--t-end", "1"],
])
def test_simulate_and_robustness_import_no_signal_control_or_matplotlib(argv, tmp_path):
    out = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv, heavy=HEAVY)], capture_output=True,
                         text=True, check=True, cwd=tmp_path)
    status, printed, loaded = json.loads(out.stdout.strip().splitlines()[-1])
    assert status == 0 and printed > 0
    assert loaded == []
