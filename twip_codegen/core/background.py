"""Run one function in a forked child process while the caller goes on (the report draws its
figures and its animation there while it simulates the next scenarios).

Matplotlib's drawing is Python and holds the GIL, and most of the report's other stages run one
core; a child process puts the figures on the other core.  The child is a ``fork`` of the caller
(nothing is pickled but the function's return value), so it is used only where ``fork`` is safe
and available (Linux); elsewhere, and with ``enabled=False``, the function runs at once, in the
caller, and :meth:`Job.result` returns what it returned.  An exception in the child is raised
again by :meth:`Job.result`: an :class:`~twip_codegen.core.errors.InputError` as itself (its one-line
message), an ``OSError`` (a full disk) as one with its number, text and file name, anything else
as a ``RuntimeError`` carrying the child's traceback.
"""

from __future__ import annotations

import sys
import traceback

from .errors import InputError

__all__ = ["Job", "start", "forking"]


def forking() -> bool:
    """True where :func:`start` runs its function in a forked child (Linux)."""
    import multiprocessing
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


class Job:
    """A function running in a child process (or already run); :meth:`result` waits for it."""

    def __init__(self, process=None, conn=None, value=None, error: BaseException | None = None):
        self._process, self._conn, self._value, self._error = process, conn, value, error

    def cancel(self) -> None:
        """End the child (if it still runs) and wait for it; :meth:`result` is then an error."""
        if self._process is not None:
            self._process.kill()
            self._process.join()
            self._conn.close()
            self._process = None
            self._error = RuntimeError("the background job was cancelled")

    def result(self):
        """Wait for the function; its return value, or its exception raised here."""
        if self._process is not None:
            try:
                kind, payload = self._conn.recv()
            except EOFError:
                kind, payload = "crash", None
            self._process.join()
            self._conn.close()
            code = self._process.exitcode
            self._process = None
            if kind == "ok":
                self._value = payload
            elif kind == "input":
                self._error = InputError(payload)
            elif kind == "os":
                self._error = OSError(*payload)
            elif kind == "error":
                self._error = RuntimeError(f"the background job failed:\n{payload}")
            else:
                self._error = RuntimeError(f"the background job's process ended with exit code {code} "
                                           "before it returned")
        if self._error is not None:
            raise self._error
        return self._value


def _child(conn, fn, args, kwargs) -> None:
    try:
        conn.send(("ok", fn(*args, **kwargs)))
    except InputError as err:
        conn.send(("input", str(err)))
    except OSError as err:      # a full disk, a removed folder: the parent reports it as itself
        conn.send(("os", (err.errno, err.strerror or str(err), err.filename)))
    except BaseException:       # noqa: BLE001 -- everything goes back to the parent
        conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


def start(fn, *args, enabled: bool = True, **kwargs) -> Job:
    """Start ``fn(*args, **kwargs)`` in a forked child; its return value must pickle."""
    if not (enabled and forking()):
        try:
            return Job(value=fn(*args, **kwargs))
        except Exception as err:        # raised by result(), as from a child
            return Job(error=err)
    import multiprocessing
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    process = ctx.Process(target=_child, args=(child, fn, args, kwargs), daemon=True)
    process.start()
    child.close()
    return Job(process, parent)
