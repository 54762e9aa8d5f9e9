"""The robust design's disk cache (:mod:`twip_codegen.control.design_cache`): a hit is the fresh design
bit for bit; a damaged, stale or foreign entry is recomputed (never trusted, never a crash); an
unwritable cache is skipped; processes designing at once all get the same design and leave one
whole file."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import unittest.mock
from dataclasses import fields

import numpy as np
import pytest

import twip_codegen as twip
import twip_codegen.control.smc_design as sd
from twip_codegen.control import design_cache

BOX = {"back_emf_constant": {"spread": 0.2}, "armature_resistance": {"spread": 0.2}, "body_mass": {"spread": 0.2}}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TWIP_CACHE", str(tmp_path))
    monkeypatch.setattr(sd, "_CACHE", {})             # no in-process hit
    return tmp_path / "designs"


def _design():
    return sd.design_robust(twip.Plant("nxtway-gs", "physics-linear"), spread=0.0, distributions=BOX, samples=0)


def _same(a, b):
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert np.array_equal(x.view(np.uint8), y.view(np.uint8)), f.name
        else:
            assert type(x) is type(y) and repr(x) == repr(y), f.name


def _refuse_computing(monkeypatch):
    def no(*args, **kwargs):
        raise AssertionError("computed although the cache holds the design")
    monkeypatch.setattr(sd, "_design", no)


def test_a_hit_is_the_fresh_design_bit_for_bit(cache, monkeypatch):
    fresh = _design()
    files = list(cache.glob("*.json"))
    assert len(files) == 1
    sd._CACHE.clear()
    _refuse_computing(monkeypatch)
    _same(_design(), fresh)
    assert list(fresh.box) == list(_design().box)             # the box's order (check_design's draws)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "edited value", "edited inputs",
                                    "not a dict", "folder"])
def test_a_damaged_entry_is_recomputed_and_replaced(cache, damage):
    fresh = _design()
    path, = cache.glob("*.json")
    text = path.read_text()
    if damage == "truncate":
        path.write_text(text[: len(text) // 2])
    elif damage == "garbage":
        path.write_bytes(os.urandom(300))
    elif damage == "empty":
        path.write_text("")
    elif damage == "not a dict":
        path.write_text("[1, 2, 3]")
    elif damage == "folder":
        path.unlink()
        path.mkdir()
    else:
        record = json.loads(text)
        body = json.loads(record["body"])
        if damage == "edited value":         # the digest no longer matches
            body["design"]["reaching_gain"] *= 2
            record["body"] = json.dumps(body)
        else:                                # a valid record, but of other inputs (digest redone)
            body["inputs"]["rate"] = 500.0
            record["body"] = json.dumps(body)
            record["sha256"] = hashlib.sha256(record["body"].encode()).hexdigest()
        path.write_text(json.dumps(record))
    sd._CACHE.clear()
    calls = []
    real = sd._design
    sd_design = (lambda *a, **k: calls.append(1) or real(*a, **k))
    with unittest.mock.patch.object(sd, "_design", sd_design):
        again = _design()
    assert calls == [1]                      # recomputed, not trusted
    _same(again, fresh)
    if damage != "folder":                   # replaced by a whole entry
        sd._CACHE.clear()
        assert design_cache.load(_inputs_of(path), sd.RobustDesign) is not None


def _inputs_of(path):
    return json.loads(json.loads(path.read_text())["body"])["inputs"]


def test_a_stale_entry_is_not_read(cache, monkeypatch):
    # Other code (another package source, library or numpy): another key, so the old file is
    # never read; the design is computed again.
    _design()
    monkeypatch.setattr(design_cache, "code_version", lambda: "other code")
    sd._CACHE.clear()
    calls = []
    real = sd._design
    monkeypatch.setattr(sd, "_design", lambda *a, **k: calls.append(1) or real(*a, **k))
    _design()
    assert calls == [1] and len(list(cache.glob("*.json"))) == 2


def test_an_unwritable_cache_is_skipped(cache, monkeypatch):
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(design_cache.tempfile, "mkstemp", refuse)
    fresh = _design()
    assert not list(cache.glob("*.json"))
    monkeypatch.undo()
    sd._CACHE.clear()
    _same(fresh, sd.design_robust(twip.Plant("nxtway-gs", "physics-linear"), spread=0.0,
                                  distributions=BOX, samples=0))


CHILD = r"""
import json, sys
import twip_codegen as twip
from twip_codegen.control.smc_design import design_robust
box = json.loads(sys.argv[1])
d = design_robust(twip.Plant("nxtway-gs", "physics-linear"), spread=0.0, distributions=box, samples=0)
print(json.dumps([d.reaching_gain.hex(), d.boundary_layer.hex(), [v.hex() for v in d.C.ravel()]]))
"""


def _with_compiled_code(folder):
    """The session's compiled library and extension (and their sidecars) copied into ``folder``, so
    that the children only design (each would otherwise compile the library first)."""
    from twip_codegen.model import native
    native.library()
    for path in (native.library_path(), native.fast_extension_path()):
        for p in (path, path.with_name(path.name + ".sha256")):
            if p.exists():
                shutil.copy2(p, folder / p.name)


def test_processes_designing_at_once_agree_and_leave_one_whole_file(tmp_path):
    _with_compiled_code(tmp_path)
    env = {**os.environ, "TWIP_CACHE": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, json.dumps(BOX)], stdout=subprocess.PIPE, text=True,
                              env=env, cwd=tmp_path) for _ in range(3)]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert len({o.strip().splitlines()[-1] for o in outs}) == 1
    files = list((tmp_path / "designs").iterdir())
    assert len(files) == 1 and files[0].suffix == ".json"       # no temporary file left
    record = json.loads(files[0].read_text())
    assert record["sha256"] == hashlib.sha256(record["body"].encode()).hexdigest()
