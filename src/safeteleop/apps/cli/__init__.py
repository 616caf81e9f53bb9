"""The ``safeteleop`` command line: :mod:`.main` builds the parser and runs a subcommand.

One module per subcommand (reproduce, sweep, fly, ros and ros2, replay, log), the
arguments they share (:mod:`.arguments`) and the signal handling every command relies on
(:mod:`safeteleop.apps.signals`). :func:`run` is the program (the ``safeteleop`` script and
``python -m safeteleop``).
"""


def run() -> None:
    """Run the program: take over SIGINT and SIGTERM first, then load and run the command.

    A signal that lands while the command line is still loading ends it at once (nothing
    was started yet); one that lands later is the command's (:func:`.main.entry`).
    """
    from safeteleop.apps import signals

    try:
        try:
            signals.install()  # a stop held back while Python started lands as it ends
            from safeteleop.apps.cli.main import entry
        except KeyboardInterrupt as stop:
            signals.exit_now(getattr(stop, "signum", 2), None)
    except KeyboardInterrupt as second:  # both stops were pending: the other one, at once
        signals.exit_now(getattr(second, "signum", 2), None)
    entry()
