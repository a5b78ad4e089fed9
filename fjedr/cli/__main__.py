"""``python -m fjedr.cli ...``: the ``fjedr`` command (what the console script runs)."""
import sys

from . import main

sys.exit(main())
