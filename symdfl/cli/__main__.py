"""``python -m symdfl.cli``."""

import sys

from . import main

sys.exit(main())
