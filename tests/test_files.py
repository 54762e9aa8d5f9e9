"""Outputs appear complete or not at all (issue 13 part 3): the atomic file and folder helpers, and
``twip`` interrupted by SIGINT or SIGTERM in the middle of writing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twip_codegen.core import files
from twip_codegen.core.errors import InputError


def test_atomic_file_replaces_on_success_and_keeps_the_old_file_on_failure(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("old\n")
    files.write_text(target, "new\n")
    assert target.read_text() == "new\n"
    with pytest.raises(KeyboardInterrupt):
        with files.atomic_file(target) as tmp:
            tmp.write_text("half")
            raise KeyboardInterrupt
    assert target.read_text() == "new\n"
    assert sorted(os.listdir(tmp_path)) == ["out.csv"]


def test_atomic_folder_new_merged_and_interrupted(tmp_path):
    target = tmp_path / "out"
    with files.atomic_folder(target) as tmp:
        (tmp / "a").write_text("1")
    assert sorted(os.listdir(tmp_path)) == ["out"] and (target / "a").read_text() == "1"
    (target / "mine").write_text("user")
    with files.atomic_folder(target) as tmp:              # an existing folder: merged
        (tmp / "a").write_text("2")
        (tmp / "b").write_text("3")
    assert sorted(os.listdir(target)) == ["a", "b", "mine"] and (target / "a").read_text() == "2"
    with pytest.raises(files.Terminated):
        with files.atomic_folder(tmp_path / "other") as tmp:
            (tmp / "a").write_text("half")
            raise files.Terminated(signal.SIGTERM)
    assert sorted(os.listdir(tmp_path)) == ["out"]


def test_output_folder_rules(tmp_path):
    (tmp_path / "earlier").mkdir()
    (tmp_path / "earlier" / "report.md").write_text("")
    (tmp_path / "earlier" / files.MANIFEST).write_text('{"command": "report"}')
    assert files.output_folder(tmp_path / "earlier", "--out", owned={"report.md"},
                               command="report") == tmp_path / "earlier"
    with pytest.raises(InputError, match="not empty"):
        files.output_folder(tmp_path / "earlier", "--out", owned={"other"}, command="report")
    files.output_folder(tmp_path / "earlier", "--out", owned=(), force=True)
    assert files.output_folder(tmp_path / "new", "--out") == tmp_path / "new"
    assert not (tmp_path / "new").exists()               # a check creates nothing
    assert sorted(os.listdir(tmp_path)) == ["earlier"]   # and leaves no probe behind


def test_sigterm_becomes_an_exception_only_inside_the_block():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(files.Terminated) as err:
        with files.signals_as_exceptions():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
    assert err.value.signum == signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is before


def _interrupt(args, cwd: Path, ready, signum) -> subprocess.CompletedProcess:
    """Start ``twip args`` in ``cwd``, wait until ``ready()`` (the output is being written), send
    ``signum`` and collect the result."""
    # SIGINT back to its default in the child: under `nohup make test` (or `make test &` without
    # job control) it is inherited as ignored, and Python then keeps ignoring it.
    proc = subprocess.Popen([sys.executable, "-m", "twip_codegen.cli", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while not ready() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, "finished before the output was being written: " + proc.stderr.read()
    assert ready(), "the output never started to be written"
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_csv_leaves_nothing(tmp_path, signum):
    # 2e6 rows: the CSV is written for several seconds, and the signal arrives meanwhile.
    res = _interrupt(["simulate", "--t-end", "200", "--rate", "10000", "--csv", "o.csv"], tmp_path,
                     lambda: any(tmp_path.glob(".o.csv.*.tmp")), signum)
    assert res.returncode == 128 + signum, res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "interrupted" in res.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_report_leaves_nothing(tmp_path, signum):
    # The report's temporary folder appears beside --out once the simulations are done and the
    # figures are being drawn.
    res = _interrupt(["report", "--t-end", "5", "--out", "rep"], tmp_path,
                     lambda: any(tmp_path.glob(".rep.*.tmp")), signum)
    assert res.returncode == 128 + signum, res.stderr[-3000:]
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert list(tmp_path.iterdir()) == []
