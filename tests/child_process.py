"""A test's child processes: what they need that the suite's own process may lack, and an
end that leaves none of them running."""

from __future__ import annotations

import signal
import time


def default_sigint() -> None:
    """SIGINT back to its default in the child (``preexec_fn``), as a terminal's Ctrl-C
    finds it. A suite run as a background job of a non-interactive shell (``nohup make
    test &``) inherits SIGINT ignored, and so would every process it starts: a Python that
    starts with SIGINT ignored never raises KeyboardInterrupt (a storage proxy then ignored
    its Ctrl-C), and upstream ``ros2 launch`` installs no signal handler, so it never stops
    on SIGINT, and SIGTERM kills it without stopping its nodes (seen beside two CPU
    burners)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def exit_codes_after_sigint(processes, grace_s=30.0):
    """SIGINT each process and wait up to ``grace_s`` for all; a process still running then
    gets SIGUSR1 (its Python stacks go to its log, cf_common.process) and SIGKILL, and its
    code is reported as "hung". Nothing is left running into the next test."""
    from cf_common.graph_runner import stop_process

    for process in processes:
        process.send_signal(signal.SIGINT)
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline and any(p.poll() is None for p in processes):
        time.sleep(0.1)
    hung = [p for p in processes if p.poll() is None]
    for process in hung:
        process.send_signal(signal.SIGUSR1)
    time.sleep(1.0 if hung else 0.0)
    for process in hung:
        stop_process(process, 0.0)
    return ["hung" if p in hung else p.returncode for p in processes]
