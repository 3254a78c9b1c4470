"""``python -m ptp_drake.cli``."""

import sys

from .main import main

sys.exit(main())
