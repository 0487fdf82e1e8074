"""``python -m mpcgen``: the mpcgen command line."""

import sys

from .cli import main

sys.exit(main())
