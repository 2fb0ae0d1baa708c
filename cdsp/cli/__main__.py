"""``python -m cdsp.cli``."""

import sys

from cdsp.cli import main

sys.exit(main())
