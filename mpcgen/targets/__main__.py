"""``python -m mpcgen.targets``: the Cortex-M4 table (and ``--readme``), see :mod:`.cli`."""

import sys

from mpcgen.targets.cli import main

if __name__ == "__main__":
    sys.exit(main())
