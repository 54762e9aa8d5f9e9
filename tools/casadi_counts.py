"""Prints the CasADi operation count (``Function.n_instructions()``) of every generated function
as JSON, from the derivation ``make derive`` runs (``derive.codegen.functions.build_functions``): the README's
table of the 3-D plant's functions (``make readme``, tools/readme_blocks.py) is written from it."""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from derive.codegen.functions import build_functions  # noqa: E402


def counts() -> dict[str, int]:
    prefix = "twip_cas_"
    return {f.function.name()[len(prefix):]: f.function.n_instructions() for f in build_functions(prefix)}


if __name__ == "__main__":
    print(json.dumps(counts(), indent=1))
