import os
import signal

from hypothesis import HealthCheck, settings

settings.register_profile(
    "default", max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "ci",
    max_examples=500,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("ci" if os.environ.get("CI") else "default")

# The tests stop real processes with SIGINT (Ctrl-C) and check how they finish. A suite
# started in the background of a non-interactive shell inherits SIGINT ignored, and so
# would every process it starts (Python keeps an ignored SIGINT ignored): give them the
# default disposition back, so that Ctrl-C means in the tests what it means at a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
