"""The build backend: scikit-build-core, with editable installs reduced to a plain ``.pth``.

Wheels and sdists are scikit-build-core's, unchanged.  An editable install (``pip install -e .``,
``make setup``) compiles nothing (``TWIP_PREBUILT=OFF`` in pyproject.toml: the runtime compiles the
C at first use, as a checkout always did) and puts the checkout on ``sys.path`` with a ``.pth``
line.  scikit-build-core would also install an import hook ahead of every ``sys.path`` entry; it is
left out, so that ``PYTHONPATH`` still wins over the editable install, as with any ``.pth``: the
mutation runner (tests/mutation/run.py) tests a copy of the tree that way.
"""

from __future__ import annotations

import base64
import hashlib
import zipfile
from pathlib import Path

from scikit_build_core.build import *  # noqa: F403  (the PEP 517 hooks)
from scikit_build_core.build import build_editable as _build_editable


def _record_line(name: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{name},sha256={digest},{len(data)}"


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    """scikit-build-core's editable wheel without its import hook (its ``.pth`` keeps only the
    path line)."""
    name = _build_editable(wheel_directory, config_settings, metadata_directory)
    path = Path(wheel_directory) / name
    with zipfile.ZipFile(path) as zf:
        entries = {info.filename: zf.read(info) for info in zf.infolist()}
    hooks = [n for n in entries if "/" not in n and n.startswith("_editable_skbc_") and n.endswith(".py")]
    modules = {n[:-3] for n in hooks}
    files = {}
    for entry, data in entries.items():
        if entry in hooks or entry.endswith(".dist-info/RECORD"):
            continue
        if "/" not in entry and entry.endswith(".pth"):
            lines = [line for line in data.decode().splitlines()
                     if line.strip() not in {f"import {m}" for m in modules}]
            data = ("\n".join(lines) + "\n").encode()
        files[entry] = data
    record = next(n for n in entries if n.endswith(".dist-info/RECORD"))
    lines = [_record_line(n, d) for n, d in files.items()] + [f"{record},,"]
    files[record] = ("\n".join(lines) + "\n").encode()
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for entry, data in files.items():
            zf.writestr(entry, data)
    return name
