"""Progress of the commands that can take more than 2 s, on stderr.

A command makes one :class:`Progress` (:func:`for_command`): it is quiet unless stderr is a
terminal and the command was not asked for ``--json``, so that logs, pipes and machine-read
output stay clean.  Stages are one line each, with the time the previous one took; a count
(``robustness``: robots done of the total) rewrites one line in place.  Nothing here prints to
stdout.  The first use of an installed package compiles the generated C
(:func:`twip_codegen.cli.first_build_notice`), which also says so here.
"""

from __future__ import annotations

import sys
import time

__all__ = ["Progress", "for_command", "NULL"]


class Progress:
    """Stage lines and a counter for one command.

    Parameters
    ----------
    command : str
        The command's name (``report``), the prefix of every line.
    enabled : bool, optional
        Print at all; default: ``stream`` is a terminal.
    stream : file, optional
        Default ``sys.stderr`` (looked up when printing, so a redirected stderr is honoured).
    """

    def __init__(self, command: str, enabled: bool | None = None, stream=None):
        self.command = command
        self._stream = stream
        self.enabled = self._isatty() if enabled is None else bool(enabled)
        self._stage = None
        self._t_stage = self._t0 = time.perf_counter()
        self._counting = False

    @property
    def stream(self):
        return self._stream if self._stream is not None else sys.stderr

    def _isatty(self) -> bool:
        try:
            return bool(self.stream.isatty())
        except (AttributeError, ValueError):       # closed or not a file
            return False

    def _write(self, text: str) -> None:
        if not self.enabled:
            return
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):             # a closed terminal must not fail the command
            self.enabled = False

    def _end_count(self) -> None:
        if self._counting:
            self._write("\n")
            self._counting = False

    def stage(self, text: str) -> None:
        """Start a stage: ``twip report: margins ... (12.3 s in)``."""
        self._end_count()
        now = time.perf_counter()
        since = f" ({now - self._t0:.1f} s in)" if self._stage is not None else ""
        self._stage, self._t_stage = text, now
        self._write(f"twip {self.command}: {text} ...{since}\n")

    def count(self, done: int, total: int, unit: str) -> None:
        """``done`` of ``total`` ``unit`` (rewrites the line in place)."""
        self._counting = True
        self._write(f"\rtwip {self.command}: {done}/{total} {unit} "
                    f"({time.perf_counter() - self._t_stage:.0f} s)")

    def done(self) -> None:
        """Close the last stage: ``twip report: done in 41.0 s``."""
        self._end_count()
        if self._stage is not None:
            self._write(f"twip {self.command}: done in {time.perf_counter() - self._t0:.1f} s\n")
            self._stage = None

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.done()
        else:
            self._end_count()


NULL = Progress("", enabled=False)
"""A progress that prints nothing (the default of the API functions)."""


def for_command(args) -> Progress:
    """The progress of a parsed command line: quiet with ``--json`` or when stderr is no terminal."""
    return Progress(args.command, enabled=None if not getattr(args, "json", False) else False)
