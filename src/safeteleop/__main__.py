"""``python -m safeteleop``: the command line."""

from safeteleop.apps.cli import run

run()
