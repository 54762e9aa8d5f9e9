"""Files and folders the user names: checks before the work starts, and atomic output.

Every path the toolkit reads or writes goes through here, so that each bad path is one readable
error (:class:`~twip_codegen.core.errors.InputError`) raised *before* any long computation, and every
output appears complete or not at all:

- :func:`input_file` / :func:`read_bytes` / :func:`read_text`: an existing, readable, regular
  file (not a folder, FIFO or device; checked before it is opened) of at most
  :data:`MAX_INPUT_BYTES`; text is UTF-8 without its byte-order mark.
- :func:`output_file` / :func:`output_folder`: the place can be written (the parent folder exists
  and accepts a new file, nothing of the wrong kind is in the way, a non-empty folder holds only
  what the command itself writes unless ``force``).
- :func:`atomic_file`, :func:`write_text`, :func:`write_bytes`: written to a unique temporary
  file (:func:`tempfile.mkstemp`) beside the target and renamed onto it, with the umask's
  permissions; a symbolic link is resolved to its target; a folder, device, FIFO or socket in
  the way is refused, saying which.
- :func:`atomic_folder`: built in a temporary folder beside the target, then renamed to it (a new
  target) or merged into it file by file (an existing one).
- :func:`signals_as_exceptions`: SIGTERM raises :class:`Terminated` (a ``KeyboardInterrupt``, as
  SIGINT does), so that the clean-up of the context managers above runs; temporaries still
  pending at interpreter exit are removed as well.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import stat
import threading
from pathlib import Path

from .errors import InputError
from .parse import MAX_TOML_DEPTH, toml_depth

__all__ = ["input_file", "read_bytes", "read_text", "output_file", "write_bytes", "resolve", "mode", "kind",
           "MAX_INPUT_BYTES", "output_folder", "atomic_file", "write_text",
           "atomic_folder", "Terminated", "signals_as_exceptions", "MANIFEST", "read_manifest"]

_PENDING: set[Path] = set()   # temporaries not yet renamed into place

# The largest input file read (robot, schedule, distribution, surface files), bytes: a schedule
# of 1000 s at 1 kHz is about 30 MB of CSV; more is a wrong file far more often than a plan.
MAX_INPUT_BYTES = 256 * 2**20
# The file that marks a folder as a command's output (atomic_folder writes it, output_folder reads
# it): only a folder holding it is taken for an earlier output and replaced without --force.
MANIFEST = ".twip-output.json"


def _read_umask() -> int:
    mask = os.umask(0o022)        # the only way to read it; at import, before any thread starts
    os.umask(mask)
    return mask


_UMASK = _read_umask()
_BLOCKED = {getattr(signal, s) for s in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, s)}


def mode(executable: bool = False) -> int:
    """The permissions a new file (``0o666``) or folder or program (``0o777``) gets under the
    process's umask, as ``open`` and ``mkdir`` would give them (a temporary is 0600 instead)."""
    return (0o777 if executable else 0o666) & ~_UMASK


def kind(st_mode: int) -> str:
    """What a file system entry is, for messages: ``a regular file``, ``a folder``, ``a FIFO
    (named pipe)``, ``a character device``, ``a block device``, ``a socket``."""
    for test, name in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a folder"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(st_mode):
            return name
    return "not a regular file"


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        import shutil  # here, not at the top: `twip robots` starts without it
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            path.unlink()
    _PENDING.discard(path)


@atexit.register
def _remove_pending() -> None:
    for path in list(_PENDING):
        _remove(path)


@contextlib.contextmanager
def _signals_held():
    """SIGINT, SIGTERM and SIGHUP held back (delivered at the end of the block), so that a
    temporary is created and listed in ``_PENDING`` as one step; a no-op where unsupported."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _BLOCKED)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _new_temporary(parent: Path, prefix: str, folder: bool, suffix: str = ".tmp") -> Path:
    """A new file (:func:`tempfile.mkstemp`) or folder (:func:`tempfile.mkdtemp`) named
    ``parent/prefix<random>.tmp``, 0600 / 0700, listed in ``_PENDING`` as it is created (the
    signals that end a command are held meanwhile), so that no signal can leave it behind."""
    import tempfile  # here, not at the top: `twip robots` starts without it
    with _signals_held():
        if folder:
            path = Path(tempfile.mkdtemp(prefix=prefix, suffix=suffix, dir=parent))
        else:
            fd, name = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=parent)
            os.close(fd)
            path = Path(name)
        _PENDING.add(path)
    return path


def _reason(err: OSError) -> str:
    return (err.strerror or str(err)).lower()


def _size(nbytes: int) -> str:
    return f"{nbytes / 2**20:.3g} MiB" if nbytes >= 2**20 else f"{nbytes} bytes"


def input_file(path, what: str, error=InputError, max_bytes: int | None = None) -> Path:
    """``path`` as a :class:`~pathlib.Path` if it is an existing regular file (a symbolic link
    to one is followed) of at most ``max_bytes`` that can be opened.

    The type is checked before the file is opened, so that a FIFO or a device never blocks or
    streams forever.

    Raises
    ------
    error (InputError by default)
        Missing, a folder, a FIFO or device, too large, or not readable; the message starts with
        ``what`` and the path.
    """
    path = Path(path)
    max_bytes = MAX_INPUT_BYTES if max_bytes is None else max_bytes
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise error(f"{what} {path} does not exist") from None
    except OSError as err:
        raise error(f"{what} {path} cannot be read: {_reason(err)}") from None
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{what} {path} is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{what} {path} is {kind(st.st_mode)}, not a regular file")
    if st.st_size > max_bytes:
        raise error(f"{what} {path} is {_size(st.st_size)}, more than the {_size(max_bytes)} an input "
                    "file may have (a wrong file?)")
    try:
        with open(path, "rb"):
            pass
    except OSError as err:
        raise error(f"{what} {path} cannot be read: {_reason(err)}") from None
    return path


def read_bytes(path, what: str, error=InputError, max_bytes: int | None = None) -> bytes:
    """The content of a file checked by :func:`input_file` (at most ``max_bytes`` are read, even
    if the file grows meanwhile)."""
    max_bytes = MAX_INPUT_BYTES if max_bytes is None else max_bytes
    path = input_file(path, what, error, max_bytes)
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as err:
        raise error(f"{what} {path} cannot be read: {_reason(err)}") from None
    if len(data) > max_bytes:
        raise error(f"{what} {path} is more than the {_size(max_bytes)} an input file may have")
    return data


def read_text(path, what: str, error=InputError, kind_of_text: str = "TOML") -> str:
    """The UTF-8 text of a file checked by :func:`input_file`, a leading byte-order mark removed
    (spreadsheet programs write one); binary content is an error, and so is TOML (``kind_of_text``
    names it) whose arrays and inline tables nest deeper than :data:`MAX_TOML_DEPTH`."""
    data = read_bytes(path, what, error)
    if b"\0" in data:
        raise error(f"{what} {path} is a binary file, not text ({kind_of_text})")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise error(f"{what} {path} is not UTF-8 text (byte {err.start}): a binary file?") from None
    if "TOML" in kind_of_text:
        depth = toml_depth(text)
        if depth > MAX_TOML_DEPTH:
            raise error(f"{what} {path} nests arrays or tables {depth} deep (at most {MAX_TOML_DEPTH}: "
                        "a generated or damaged file?)")
    return text


def _probe(folder: Path, what: str, shown: Path) -> None:
    """Create and delete a file in ``folder``: the one check that also holds for root and ACLs."""
    try:
        probe = _new_temporary(folder, ".twip-probe-", folder=False)
    except OSError as err:
        raise InputError(f"{what} {shown}: cannot write in {folder}: {_reason(err)}") from None
    _remove(probe)


def _parent(path: Path, what: str, shown: Path | None = None) -> Path:
    shown = path if shown is None else shown
    parent = path.absolute().parent
    if not parent.exists():
        raise InputError(f"{what} {shown}: the folder {parent} does not exist (create it first)")
    if not parent.is_dir():
        raise InputError(f"{what} {shown}: {parent} is a file, not a folder")
    return parent


def resolve(path) -> Path:
    """``path`` with its symbolic links resolved (also a dangling one: its target is written),
    so that an output replaces the link's target and the link stays."""
    return Path(os.path.realpath(Path(path)))


def _file_target(path, what: str) -> Path:
    """The resolved file an output to ``path`` replaces; refuses a folder or a special file."""
    path = Path(path)
    target = resolve(path)
    try:
        st = os.stat(target)
    except (FileNotFoundError, NotADirectoryError):
        return target                     # a new file (the parent is checked by the caller)
    except OSError as err:
        raise InputError(f"{what} {path}: cannot be written: {_reason(err)}") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{what} {path} is a folder; give a file name")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{what} {path} is {kind(st.st_mode)}, not a regular file; an output "
                         "replaces a regular file or creates one: give a file name")
    return target


def output_file(path, what: str) -> Path:
    """``path`` as a Path if a file can be written there (replacing an existing regular file, or
    the target of a symbolic link).

    Raises
    ------
    InputError
        It is a folder, a device, a FIFO or a socket, its parent folder is missing, or the place
        is read-only.
    """
    path = Path(path)
    target = _file_target(path, what)
    _probe(_parent(target, what, path), what, path)
    return path


def read_manifest(folder) -> dict | None:
    """The output manifest (:data:`MANIFEST`) in ``folder`` as a dict, None if there is none or it
    is not a small regular JSON file naming a command."""
    import json
    path = Path(folder) / MANIFEST
    try:
        st = os.lstat(path)
        if not stat.S_ISREG(st.st_mode) or st.st_size > 2**20:
            return None
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("command"), str) else None


def _in_the_way(target: Path, names, what: str, shown: Path) -> None:
    """Refuse (even with ``--force``) a folder, FIFO, device or socket at a name the command writes:
    the move at the end would fail after the work, leaving part of the output."""
    for name in sorted(set(names)):
        try:
            found = os.stat(target / name).st_mode
        except FileNotFoundError:
            continue
        except OSError as err:
            raise InputError(f"{what} {shown}: {name} cannot be replaced: {_reason(err)}") from None
        if not stat.S_ISREG(found):
            raise InputError(f"{what} {shown}: {name} in it is {kind(found)}, where this command writes a "
                             "file; remove it or give another folder")


def output_folder(path, what: str, owned=(), force: bool = False, command: str | None = None) -> Path:
    """``path`` as a Path if a folder of output can be written there.

    Parameters
    ----------
    path : str or Path
        A new folder (its parent must exist), an empty folder, or an earlier output of the same
        command: a folder holding that command's manifest (:data:`MANIFEST`, written by
        :func:`atomic_folder`) and only names in ``owned``, which are replaced.  A symbolic link
        stands for its target.
    what : str
        The option, for messages (``"--out"``).
    owned : collection of str
        The file names the command writes (each must be free or a regular file, even with ``force``).
    force : bool
        Write into a non-empty folder anyway: the ``owned`` names are replaced, other files stay.
    command : str, optional
        The command whose manifest marks its earlier output (``"report"``); None: only a new or
        empty folder (or ``force``).

    Raises
    ------
    InputError
        An existing file is in the way, the parent folder is missing, the place is read-only, one
        of ``owned`` is a folder or a special file, or the folder holds anything but an earlier
        output of ``command`` (without ``force``).
    """
    path = Path(path)
    target = resolve(path)
    if target.exists() and not target.is_dir():
        found = os.stat(target).st_mode
        raise InputError(f"{what} {path} is {'a file' if stat.S_ISREG(found) else kind(found)}, "
                         "not a folder")
    if not target.exists():
        _probe(_parent(target, what, path), what, path)
        return path
    names = sorted(p.name for p in target.iterdir())
    mine = set(owned) | ({MANIFEST} if command else set())
    foreign = [name for name in names if name not in mine]
    manifest = read_manifest(target) if command else None
    earlier = manifest is not None and manifest["command"] == command
    if names and not force and (foreign or not earlier):
        shown = foreign or names
        holds = f"it holds {shown[0]!r}" + (f" and {len(shown) - 1} more" if len(shown) > 1 else "")
        if not command:
            raise InputError(f"{what} {path} is not an empty folder ({holds}); give a new or empty folder")
        raise InputError(f"{what} {path} is not empty and not an earlier output of twip {command} "
                         f"({holds}; an earlier output holds its {MANIFEST}); give a new or empty "
                         "folder, or --force to write into it (replacing only the files this command writes)")
    _in_the_way(target, mine, what, path)
    _probe(target, what, path)
    return path


@contextlib.contextmanager
def atomic_file(path, what: str = "output", executable: bool = False, suffix: str = ".tmp"):
    """Yield a unique temporary path beside ``path``'s target; on success it gets the umask's
    permissions (:func:`mode`) and is renamed onto the target.

    A symbolic link is resolved (its target is replaced, the link stays); a folder, device,
    FIFO or socket in the way is an :class:`InputError` before anything is written.  On any
    exception (also ``KeyboardInterrupt`` and :class:`Terminated`) the temporary is removed and
    the target is left as it was.  ``suffix`` ends the temporary's name (for writers that pick
    the format by it).
    """
    target = _file_target(path, what)
    tmp = _new_temporary(target.parent, f".{target.name}.", folder=False, suffix=suffix)
    try:
        yield tmp
        os.chmod(tmp, mode(executable))
        os.replace(tmp, target)
        _PENDING.discard(tmp)
    finally:
        if tmp in _PENDING:
            _remove(tmp)


def write_text(path, text: str, what: str = "output") -> None:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_file`)."""
    with atomic_file(path, what) as tmp:
        tmp.write_text(text)


def write_bytes(path, data: bytes, what: str = "output", executable: bool = False) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_file`)."""
    with atomic_file(path, what, executable) as tmp:
        tmp.write_bytes(data)


@contextlib.contextmanager
def _folder_locked(folder: Path):
    """An exclusive ``flock`` on ``folder`` (its parent's entries are changed under it), so that
    two commands finishing at once move their outputs one after the other; a no-op where
    ``fcntl`` is missing."""
    try:
        import fcntl
    except ImportError:                   # not POSIX: no lock
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)    # held for a few renames only
        yield
    finally:
        os.close(fd)                      # releases the lock


def _listing(folder: Path) -> set[str] | None:
    try:
        return {p.name for p in folder.iterdir()}
    except (FileNotFoundError, NotADirectoryError):
        return None


@contextlib.contextmanager
def atomic_folder(target, command: str | None = None):
    """Yield a temporary folder beside ``target``; on success its files become ``target``'s.

    A new ``target`` is the temporary folder, given the umask's permissions, renamed (one
    atomic step); an existing one gets each file renamed into it.  A symbolic link stands for
    its target.  With ``command``, the folder gets that command's manifest (:data:`MANIFEST`:
    the command and the files), which marks it as an earlier output for :func:`output_folder`.
    The move happens under a lock of the parent folder and is refused (an :class:`InputError`,
    nothing moved) if meanwhile ``target`` appeared, or one of the names being written appeared
    in it, or one of them is a folder or special file: another command wrote there at the same
    time.  On any exception the temporary folder is removed.
    """
    import json
    target = resolve(target)
    before = _listing(target)
    tmp = _new_temporary(target.parent, f".{target.name}.", folder=True)
    try:
        yield tmp
        if command:
            names = sorted(p.name for p in tmp.iterdir())
            (tmp / MANIFEST).write_text(json.dumps({"command": command, "files": names}, indent=1) + "\n")
        entries = sorted(tmp.iterdir())
        with _folder_locked(target.parent):
            now = _listing(target)
            if before is None and now is not None:
                raise InputError(f"{target} was created by another process while this command ran; "
                                 "nothing was written into it (give each run its own folder)")
            appeared = sorted({e.name for e in entries} & ((now or set()) - (before or set())))
            if appeared:
                raise InputError(f"{target}: {appeared[0]} appeared in it while this command ran (another "
                                 "process writing the same folder?); nothing was written into it")
            if now is None:
                os.chmod(tmp, mode(executable=True))
                os.rename(tmp, target)
            else:
                _in_the_way(target, [e.name for e in entries], "output folder", target)
                for entry in entries:
                    os.replace(entry, target / entry.name)
        _PENDING.discard(tmp)
    finally:
        if tmp.exists():
            _remove(tmp)
        _PENDING.discard(tmp)


class Terminated(KeyboardInterrupt):
    """SIGTERM (or another signal turned into an exception), with its number."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(int(signum))       # args == (signum,): re-creating it gives the same
        self.signum = int(signum)

    def __str__(self) -> str:
        return signal.Signals(self.signum).name


def _raise(signum, frame):
    raise Terminated(signum)


@contextlib.contextmanager
def signals_as_exceptions():
    """Within the block, SIGTERM and SIGHUP raise :class:`Terminated` (SIGINT already raises
    ``KeyboardInterrupt``); the previous handlers are restored afterwards.  A no-op outside the
    main thread, where Python cannot set handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    names = [s for s in ("SIGTERM", "SIGHUP") if hasattr(signal, s)]
    previous = {s: signal.signal(getattr(signal, s), _raise) for s in names}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(getattr(signal, s), handler)
