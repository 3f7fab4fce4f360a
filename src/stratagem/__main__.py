"""``python -m stratagem``: the same as the ``stratagem`` console script."""

import sys

from stratagem.cli import main

if __name__ == "__main__":
    sys.exit(main())
