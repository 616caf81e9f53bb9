"""The command line as a user runs it: ``python -m safeteleop ...`` in a process of its own."""

import subprocess
import sys


def run_cli(*args, timeout=300, **options):
    """Run ``safeteleop ARGS`` to its end; its exit status and its output, as text.

    ``options`` go to :func:`subprocess.run` (``cwd``, ``env``).
    """
    return subprocess.run(
        [sys.executable, "-m", "safeteleop", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        **options,
    )


def start_cli(*args, **options):
    """Start ``safeteleop ARGS`` in a session of its own, its output and errors on one pipe.

    Stopped by signalling its group (:func:`tests.waiting.stop_group`). ``options`` go to
    :class:`subprocess.Popen` (``env``, ``text``).
    """
    return subprocess.Popen(
        [sys.executable, "-m", "safeteleop", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        **options,
    )
