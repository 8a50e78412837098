"""``python -m go2_safety`` is the same as the ``go2-safety`` console script."""

import sys

from go2_safety.cli import main

sys.exit(main())
