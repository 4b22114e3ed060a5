"""``python -m mi_bandlimit.tuning`` (or ``python -m tuning`` from a checkout): see :mod:`.cli`."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
