"""``python -m twip_codegen.cli``: the ``twip`` command line (as ``python -m twip_codegen``)."""

import sys

from . import main

if __name__ == "__main__":
    sys.exit(main())
