"""``python -m mpcgen``: the mpcgen command line."""

import sys

from mpcgen.cli import main

if __name__ == "__main__":
    sys.exit(main())
