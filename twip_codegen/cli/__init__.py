"""The ``twip`` command line: :func:`main` runs one command.

Errors in what the user typed are one readable line on stderr and exit status 2, never a
traceback.  Vectors are comma-separated and may start with a minus sign (``--x0 -0.1,0,0,0,0,0``).

Each command is a request built from its options, one library call that runs it, and the
rendering of what it returns; the parser is :mod:`.parser`, the commands are by family:
:mod:`.model` (robots, linearize, rhs, errata, model), :mod:`.simulate`, :mod:`.design`,
:mod:`.studies` (report, margins, robustness) and :mod:`.export`.
"""

from __future__ import annotations

import sys

from ..core import files
from ..core.errors import TwipError
from .parser import build_parser

__all__ = ["main", "build_parser", "first_build_notice"]

# numpy is imported in the functions that use it, not here: `twip robots` (and `--help`,
# `--version`) start without it (tests/test_startup.py).

VECTOR_OPTIONS = ("--x0", "--x", "--u", "--d", "--push", "--wheel-force", "--noise", "--input-offset")


def _join_negative_vectors(argv: list[str]) -> list[str]:
    """``--x0 -0.1,0`` -> ``--x0=-0.1,0``, so argparse does not take the value for an option."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in VECTOR_OPTIONS and i + 1 < len(argv):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def first_build_notice(progress) -> None:
    """Say so before the runtime library is compiled (first use: 7-11 s, more under load)."""
    if not progress.enabled:
        return
    from ..model.native import _prebuilt, library_path
    try:                                           # a wheel's prebuilt library: nothing is compiled
        missing = not library_path().exists() and _prebuilt("library") is None
    except Exception:                              # a broken tree: the command itself reports it
        return
    if missing:
        progress.stage("compiling the generated C once (first use; later runs load the cached library)")


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit status (0, 2 on bad input, 128 + the signal number when
    interrupted: 130 for Ctrl-C, 143 for SIGTERM)."""
    argv = _join_negative_vectors(list(sys.argv[1:] if argv is None else argv))
    parser = build_parser(argv[0] if argv[:1] == ["robots"] else None)
    args = parser.parse_args(argv)
    from ..core.progress import for_command
    args.progress = for_command(args)       # stderr, quiet with --json or when not a terminal
    with files.signals_as_exceptions():
        try:
            if args.command not in ("robots", "errata", "model"):
                first_build_notice(args.progress)
            return args.func(args)
        except TwipError as err:
            print(f"twip {args.command}: error: {err}", file=sys.stderr)
            return 2
        except BrokenPipeError:
            return 0
        except KeyboardInterrupt as err:
            return _interrupted(args.command, err)
        except Exception as err:
            # A signal during the import of a C extension surfaces as an ImportError caused by it.
            cause = err
            while cause is not None and not isinstance(cause, KeyboardInterrupt):
                cause = cause.__cause__ or cause.__context__
            if cause is not None:
                return _interrupted(args.command, cause)
            if isinstance(err, OSError):
                return _os_error(args.command, err, getattr(args, "out", None))
            if isinstance(err, RecursionError):  # input nested deeper than the checks foresaw
                print(f"twip {args.command}: error: an input nests too deeply to be read (arrays or "
                      "tables inside each other)", file=sys.stderr)
                return 2
            if isinstance(err, MemoryError):     # the estimates should refuse first
                print(f"twip {args.command}: error: out of memory; try a shorter --t-end, a lower "
                      "--rate or fewer --samples", file=sys.stderr)
                return 2
            raise


def _interrupted(command: str, err: KeyboardInterrupt) -> int:
    signum = getattr(err, "signum", 2)
    print(f"twip {command}: interrupted ({'Ctrl-C' if signum == 2 else err}); "
          "no partial output was left", file=sys.stderr)
    return 128 + signum


def _os_error(command: str, err: OSError, out=None) -> int:
    """A file error no check foresaw: still one line.  A full disk or quota names the output
    being written (the file named by the error may be a source being copied)."""
    import errno
    if err.errno in (errno.ENOSPC, errno.EDQUOT):
        where = f" while writing {out}" if out else ""
        print(f"twip {command}: error: {(err.strerror or 'no space left on device').lower()}{where}; "
              "nothing was written (the temporary files were removed): free some space and run again",
              file=sys.stderr)
        return 2
    where = f": {err.filename}" if err.filename else ""
    print(f"twip {command}: error: {(err.strerror or str(err)).lower()}{where}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
