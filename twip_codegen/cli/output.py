"""What every command prints the same way: strict JSON on stdout, and which file it wrote."""

from __future__ import annotations

import sys

__all__ = ["json_text", "wrote"]


def json_text(data, **kwargs) -> str:
    """Strict JSON: inf and NaN become null (each command says what a null means in a status)."""
    from ..core.jsonio import dumps
    return dumps(data, **kwargs)


def wrote(args, text: str) -> None:
    """Say which file a command wrote: on stdout, or on stderr with --json (stdout is the JSON)."""
    print(f"wrote {text}", file=sys.stderr if getattr(args, "json", False) else sys.stdout)
