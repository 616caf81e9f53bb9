"""``python -m safeteleop``: the command line."""

import sys

from safeteleop.apps.cli import main

sys.exit(main())
