"""The cache of compiled files (the runtime library, the one-state extension) and what on disk is
not trusted.

- **Where**: ``$TWIP_CACHE`` if set (``~`` expanded; blank refused), else the user cache folder of
  :func:`platformdirs.user_cache_dir` (``$XDG_CACHE_HOME/twip-codegen``, by default
  ``~/.cache/twip-codegen``, on Linux) (:func:`cache_dir`).  :mod:`twip_codegen.model.build` writes
  into it, keyed by a hash of the sources and the compiler command.
- Every cached file has a sidecar ``<name>.sha256`` with its size and SHA-256, written before it
  is renamed into place (one that is not a small regular file is not read, and is replaced);
  a cached file whose size or hash differs (truncated, replaced) is rebuilt, with one line on
  stderr, before it is loaded (a truncated library would crash the process when mapped):
  :func:`_damage`, :func:`_cached`.  The wheel's prebuilt files are checked the same way.
- Cached files get the umask's permissions (0755 by the usual umask 022), so that a cache can
  be shared.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

from ..core.errors import BuildError

__all__ = ["cache_dir", "clear_special"]


def cache_dir() -> Path:
    """Where compiled libraries are kept: ``$TWIP_CACHE``, else the user cache folder."""
    env = os.environ.get("TWIP_CACHE")
    if env is not None and env != "":
        if not env.strip():
            raise BuildError(f"TWIP_CACHE = {env!r} is blank; unset it (the user cache folder) or give "
                             "a folder")
        return Path(os.path.expanduser(env))    # ~/x is the home's x, not a folder named ~ here
    from platformdirs import user_cache_dir
    return Path(user_cache_dir("twip-codegen", appauthor=False))


def _cache_folder(folder: Path) -> None:
    """Create the cache folder, or raise :class:`BuildError` saying why ``TWIP_CACHE`` is unusable."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise BuildError(f"TWIP_CACHE: {folder} is a file, not a folder; point TWIP_CACHE at a "
                         "folder") from None
    except OSError as err:
        raise BuildError(f"TWIP_CACHE: cannot create the cache folder {folder}: "
                         f"{(err.strerror or str(err)).lower()}") from None


def clear_special(path: Path) -> None:
    """Remove whatever is at the cache entry ``path`` if it is not a regular file (a FIFO, a
    socket, a folder): the cache's names are the toolkit's, and an output refuses such a thing
    in its place (issue 34: a FIFO there made every command wait for ever)."""
    import shutil
    import stat
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    if stat.S_ISDIR(mode):
        shutil.rmtree(path)
    elif not stat.S_ISREG(mode):
        os.unlink(path)


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _write_sidecar(target: Path, data: bytes) -> None:
    """``<target>.sha256``: ``<size> <sha256>`` of the file about to be renamed onto ``target``
    (written first: a target without a matching sidecar is rebuilt, never trusted)."""
    from ..core.files import write_text
    sidecar = _sidecar(target)
    clear_special(sidecar)
    write_text(sidecar, f"{len(data)} {hashlib.sha256(data).hexdigest()}\n", "TWIP_CACHE")


def _damage(path: Path) -> str | None:
    """Why the cached file ``path`` cannot be trusted, or None if its size and hash match its
    sidecar."""
    from ..core.errors import InputError
    from ..core.files import read_bytes
    if not path.is_file():
        return "missing"              # (also: TWIP_CACHE is a file; the build says so)
    if not _sidecar(path).exists():
        return "it has no size and hash record"
    try:                              # a regular file of a few bytes: a FIFO is refused, not read
        size, digest = read_bytes(_sidecar(path), "record", max_bytes=4096).decode().split()
        st = path.stat()
    except (InputError, OSError, ValueError, UnicodeDecodeError):
        return "its size and hash record is unreadable or not a regular file"
    if st.st_size != int(size):
        return f"{st.st_size} bytes instead of {size}"
    with open(path, "rb") as fh:
        if hashlib.file_digest(fh, "sha256").hexdigest() != digest:
            return "its SHA-256 differs from the one recorded at build"
    return None


def _cached(path: Path, build) -> None:
    """Make sure ``path`` is an intact cached file: build it if missing, rebuild it (one line on
    stderr) if damaged."""
    reason = _damage(path)
    if reason is None:
        return
    if reason != "missing":
        print(f"twip: the cached {path} is damaged ({reason}); rebuilding it", file=sys.stderr)
    build()
