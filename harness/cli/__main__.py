"""``python -m harness.cli ...``: the same as the ``attractor-dob`` command."""
import sys

from harness.cli import main

sys.exit(main())
