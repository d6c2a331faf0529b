"""What a test's child process needs that the suite's own process may lack."""

from __future__ import annotations

import signal


def default_sigint() -> None:
    """SIGINT back to its default in the child (``preexec_fn``), as a terminal's Ctrl-C
    finds it. A suite run as a background job of a non-interactive shell (``nohup make
    test &``) inherits SIGINT ignored, and so would every process it starts: a Python that
    starts with SIGINT ignored never raises KeyboardInterrupt (a storage proxy then ignored
    its Ctrl-C), and upstream ``ros2 launch`` installs no signal handler, so it never stops
    on SIGINT, and SIGTERM kills it without stopping its nodes (seen beside two CPU
    burners)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
