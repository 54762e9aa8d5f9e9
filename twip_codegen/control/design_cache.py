"""The robust sliding-mode design (:func:`twip_codegen.control.smc_design.design_robust`) and the
real-loop tuning's choice (:func:`twip_codegen.control.realloop.tune`) kept on disk.

The design is deterministic: the same robot, box, rate, voltage limit and options with the same
code give the same numbers.  So every command that designs the default ``robust`` surface
(``twip simulate``, ``export``, ``report``, ...) computes it once per machine and reads it after.

Rules (as for the compiled library's cache, :mod:`twip_codegen.model.native`):

- **Where**: ``<cache>/designs/<key>.json``, ``<cache>`` = :func:`twip_codegen.model.native.cache_dir`
  (``$TWIP_CACHE`` or the user cache folder).
- **Key**: SHA-256 of every input of the design (the robot's parameter vector as exact floats,
  its model and voltage limit, the box, rate, limit, poles, ``x0``, options, samples, seed,
  horizon) and of the code: the package's Python sources, the compiled library's cache key (the
  generated and runtime C, the flags) and numpy's version.  A change of any of them is another
  key: a stale entry is never read.
- **Integrity**: the file holds its inputs and the design with their SHA-256; a file that does
  not parse, whose digest differs (truncated, edited) or whose inputs are not the ones asked for
  is ignored and replaced by a fresh computation: a damaged cache never stops a command nor
  changes its answer.  Floats are stored as ``repr`` (exact round trip).
- **Writes** go to a temporary file in the same folder, renamed onto the key (atomic: processes
  designing the same robot at once each write the same bytes; a reader sees a whole file or
  none).  A cache that cannot be written (read-only, full) is skipped without a word.
- Refusals (no design exists) are not stored: they are computed again.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import fields
from functools import lru_cache
from pathlib import Path

import numpy as np

__all__ = ["load", "store", "cache_key", "code_version"]

FORMAT = 1                 # the file layout; another value is another key


@lru_cache(maxsize=None)
def code_version() -> str:
    """SHA-256 of what the design's numbers depend on besides its inputs: the package's Python
    sources, the compiled library's key and numpy's version.

    The sources' digest is computed once for each state of the files (each one's path, size,
    modification time in ns and inode: any edit changes one of them) and kept in the cache folder
    (``design-code/<stamp>.txt``), so that a command does not read the whole
    package again to find a design (about 15 ms of the start-up of ``twip simulate``)."""
    from ..model import native
    from ..model.build import settled
    head = f"format {FORMAT}\0numpy {np.__version__}\0".encode() + native.library_path().name.encode() + b"\0"
    package = Path(__file__).resolve().parents[1]     # every module of twip_codegen
    sources = sorted(package.rglob("*.py"))
    stamp = hashlib.sha256(head)
    mtimes = []
    for src in sources:
        st = src.stat()
        mtimes.append(st.st_mtime_ns)
        stamp.update(f"{src.relative_to(package)}:{st.st_size}:{st.st_mtime_ns}:{st.st_ino}\0".encode())
    memo = native.cache_dir() / "design-code" / f"{stamp.hexdigest()[:32]}.txt"
    try:
        text = memo.read_text().strip()
        if len(text) == 64 and all(c in "0123456789abcdef" for c in text):
            return text
    except OSError:
        pass
    digest = hashlib.sha256(head)
    for src in sources:
        digest.update(str(src.relative_to(package)).encode() + b"=" + src.read_bytes() + b"\0")
    version = digest.hexdigest()
    if settled(mtimes):                                # not a source written in the last 2 s
        _write_atomic(memo, version + "\n")
    return version


def _write_atomic(path: Path, text: str) -> None:
    """``text`` into ``path`` through a temporary file renamed onto it; silently skipped if the
    cache folder cannot be written."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(text)
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
    except OSError:
        return


def _canonical(value):
    """JSON-ready, exact: floats as their repr (through json), complex as [re, im], arrays as
    nested lists, tuples as lists, dicts in their order (the box's order matters)."""
    if isinstance(value, np.ndarray):
        return _canonical(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
    if isinstance(value, complex):
        return {"re": value.real, "im": value.imag}
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, bytes):
        return value.hex()
    return value


def _dumps(value) -> str:
    return json.dumps(_canonical(value), separators=(",", ":"))


def cache_key(inputs: dict) -> str:
    """The file name's key for these design inputs (see the module)."""
    return hashlib.sha256((code_version() + "\0" + _dumps(inputs)).encode()).hexdigest()[:32]


def _path(key: str) -> Path:
    from ..model.native import cache_dir
    return cache_dir() / "designs" / f"{key}.json"


def _complex(rows) -> np.ndarray:
    return np.array([complex(r["re"], r["im"]) for r in rows], dtype=complex)


def _encode(design) -> dict:
    return {f.name: _canonical(getattr(design, f.name)) for f in fields(design)}


def _decode(data: dict, cls):
    """A ``RobustDesign`` from :func:`_encode`'s dict (the types its constructor gives); a class
    with a ``from_cache`` classmethod decodes itself."""
    if hasattr(cls, "from_cache"):
        return cls.from_cache(data)
    out = dict(data)
    for name in ("C", "K", "M"):
        out[name] = np.array(data[name], dtype=float)
    for name in ("poles", "sampled_poles", "sampled_poles_s"):
        out[name] = _complex(data[name])
    out["gain_range"] = tuple(float(v) for v in data["gain_range"])
    for name in ("reaching_gain", "boundary_layer", "voltage_limit", "yaw_pole", "mismatch_bound",
                 "voltage_needed", "rate", "margin"):
        out[name] = float(data[name])
    out["robots"], out["sampled"] = int(data["robots"]), bool(data["sampled"])
    shapes = {"C": (2, 6), "K": (2, 6), "M": (2, 2), "poles": (3,), "sampled_poles": (4,), "sampled_poles_s": (4,)}
    if any(out[name].shape != shape for name, shape in shapes.items()):
        raise ValueError("shapes differ")
    if set(out) != {f.name for f in fields(cls)}:
        raise ValueError("fields differ")
    return cls(**out)


def load(inputs: dict, cls):
    """The stored design for ``inputs``, or None (none stored, unreadable, damaged, other
    inputs: see the module)."""
    try:
        from ..core.files import read_text  # a regular file of bounded size only (not a FIFO)

        text = read_text(_path(cache_key(inputs)), "design cache entry", ValueError, "JSON")
        record = json.loads(text)
        body = record["body"]
        if record.get("sha256") != hashlib.sha256(body.encode()).hexdigest():
            return None
        content = json.loads(body)
        if content["inputs"] != json.loads(_dumps(inputs)) or content["code"] != code_version():
            return None
        return _decode(content["design"], cls)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def store(inputs: dict, design) -> None:
    """Keep ``design`` for ``inputs`` (atomically; silently skipped if the cache is not writable)."""
    try:
        body = json.dumps({"inputs": json.loads(_dumps(inputs)), "code": code_version(),
                           "design": _encode(design)})          # in the design's own order (box)
        text = json.dumps({"sha256": hashlib.sha256(body.encode()).hexdigest(), "body": body}) + "\n"
        _write_atomic(_path(cache_key(inputs)), text)
    except (OSError, TypeError, ValueError):
        return
