"""What every command prints the same way: which file it wrote (the JSON itself comes from each
outcome's ``to_json()``, strict through :mod:`twip_codegen.core.jsonio`)."""

from __future__ import annotations

import sys

__all__ = ["wrote"]


def wrote(args, text: str) -> None:
    """Say which file a command wrote: on stdout, or on stderr with --json (stdout is the JSON)."""
    print(f"wrote {text}", file=sys.stderr if getattr(args, "json", False) else sys.stdout)
