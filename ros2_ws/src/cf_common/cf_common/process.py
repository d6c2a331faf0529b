"""The Jazzy ``main()`` shape shared by every node executable."""
from __future__ import annotations

import faulthandler
import os
import re
import signal
import sys
from typing import Callable

import rclpy
import rclpy.parameter
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException

from cf_core.parameters import ParameterError

# How long a node's DDS teardown (destroy_node, shutdown) may take once its work is done.
# It takes milliseconds; once, after its bridge was SIGKILLed, a controller hung inside
# rcl_node_fini with the GIL held (CI, stop 22), where no Python code can run again.
TEARDOWN_LIMIT_S = 15.0


# the wait for a controller's parameter service in a swap (bridge, scripts/swap.py): long
# enough for a loaded 2-core machine, where discovery of a node's services can lag seconds
SWAP_TIMEOUT_S = 30.0


class NodeFailure(RuntimeError):
    """A node finished its work but not as asked: one line, exit status 1."""


def default_discovery() -> None:
    """Localhost-only discovery unless the user chose otherwise."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def participant_keeper() -> object:
    """A hidden node with no endpoints that holds this process's DDS participant open.

    rmw_fastrtps destroys the participant with the process's last node, and there Fast DDS
    2.14 can hang for ever: ``destroy_participant`` waits in
    ``DomainParticipant::set_listener(nullptr)`` (no timeout, busy on steady_clock) for a
    discovery callback to finish, while that callback (``onWriterDiscovery``, another
    participant's endpoints being removed) waits for a mutex the destroying side holds.
    Captured with gdb after a bridge exited and ten controllers stopped at once (3 of 60
    rounds, docs/RELIABILITY.md). With the keeper, destroying the node's own node still
    removes its endpoints and its entry in the ROS graph at once, and the participant is
    left to the process's end (``run_node`` exits without a DDS teardown): peers drop it
    when its lease expires.
    """
    return rclpy.create_node(f"_cf_participant_keeper_{os.getpid()}", enable_rosout=False,
                             start_parameter_services=False, parameter_overrides=[
                                 rclpy.parameter.Parameter("start_type_description_service",
                                                           value=False)])


SHM_SEGMENT = re.compile(r"/dev/shm/(fastrtps_[0-9a-f]{16})_el")


def remove_own_shm_segments() -> int:
    """Unlink this process's own Fast DDS shared-memory segment (the one whose lock file
    it holds open), as the participant's destructor would: a process that ends without
    destroying its participant (``participant_keeper``) would otherwise leave ~0.5 MB in
    /dev/shm. Peers that mapped it keep their mapping; shared port files are left alone.
    Returns how many files were removed (0 where /proc is not there)."""
    removed = 0
    try:
        descriptors = os.listdir("/proc/self/fd")
    except OSError:
        return 0
    for descriptor in descriptors:
        try:
            target = os.readlink(f"/proc/self/fd/{descriptor}")
        except OSError:
            continue
        match = SHM_SEGMENT.fullmatch(target)
        if match is None:
            continue
        for path in (f"/dev/shm/{match[1]}", target):
            try:
                os.unlink(path)
                removed += 1
            except FileNotFoundError:
                pass
    return removed


def run_node(make_and_spin: Callable[[], None], name: str, own_signals: bool = False,
             exit_process: bool = True) -> int:
    """init, run, and always shut down; a configuration error is one line and exit 2.

    ``exit_process`` (the executables): end the process with the exit status once the
    node's work and its own teardown are done, without destroying the DDS participant
    (``participant_keeper`` says why); False returns the status instead.

    ``own_signals``: rclpy installs no signal handlers; SIGINT/SIGTERM raise
    KeyboardInterrupt from before the node is made (``interrupt_on_signals``), and a node
    may then install its own (to stop between callbacks rather than inside one).
    ``CF_PROFILE_DIR`` in the environment: the node runs under cProfile and writes
    ``NAME-PID.prof`` there when it ends (``scripts/bench.py --profile`` reads them).
    SIGUSR1 prints every thread's Python stack to stderr, so a node that hangs can be
    inspected (``kill -USR1 PID``) before it is killed.
    """
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    default_discovery()
    if own_signals:
        from rclpy.signals import SignalHandlerOptions
        rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    else:
        rclpy.init(args=sys.argv)
    keeper = participant_keeper() if exit_process else None
    profile_dir = os.environ.get("CF_PROFILE_DIR")
    profiler = None
    if profile_dir:
        import cProfile
        profiler = cProfile.Profile()
        profiler.enable()
    try:
        if own_signals:
            # before the node exists: one that inherited SIGINT as ignored (a background job
            # of a non-interactive shell) would otherwise lose a SIGINT sent once it shows in
            # the graph and before it spins (seen under load: a controller never stopped)
            interrupt_on_signals()
        make_and_spin()
        code = 0
    except ParameterError as error:
        print(f"{name}: error: {error}", file=sys.stderr)
        code = 2
    except ParameterException as error:  # rclpy's own checks: type, range (descriptor)
        print(f"{name}: error: {error}", file=sys.stderr)
        code = 2
    except NodeFailure as error:
        print(f"{name}: error: {error}", file=sys.stderr)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        limit_teardown()
        if keeper is None:
            rclpy.try_shutdown()
        faulthandler.cancel_dump_traceback_later()
        if profiler is not None:
            profiler.disable()
            os.makedirs(profile_dir, exist_ok=True)
            profiler.dump_stats(os.path.join(profile_dir, f"{name}-{os.getpid()}.prof"))
    if keeper is not None:
        remove_own_shm_segments()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)  # the participant goes with the process (participant_keeper)
    return code



def limit_teardown() -> None:
    """From now on the process ends within ``TEARDOWN_LIMIT_S``: call it when a node's work
    is done, before ``destroy_node``. A teardown that hangs in DDS then prints every
    thread's stack ("Timeout (0:00:15)!") and exits with code 1, rather than never exiting.

    The limit is faulthandler's watchdog, a C thread: a hang inside rclpy's C++ code holds
    the GIL, so neither a Python thread nor a signal handler could act on it. Calling it
    again restarts the limit.
    """
    faulthandler.dump_traceback_later(TEARDOWN_LIMIT_S, exit=True)


def interrupt_on_signals() -> None:
    """Make SIGINT and SIGTERM raise KeyboardInterrupt, for ``own_signals`` nodes.

    Installed explicitly, not left to Python's default: a process started in the background
    of a non-interactive shell (``nohup ... &``, some CI runners) inherits SIGINT as
    *ignored*, and Python then installs no KeyboardInterrupt handler, so the node would
    never stop on SIGINT.
    """

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)


def stop_on_signals() -> Callable[[], bool]:
    """SIGINT and SIGTERM ask the spin to stop between callbacks; a second one interrupts at
    once (KeyboardInterrupt), for a callback that never returns.

    Raising from the first signal would end a callback halfway, and rclpy's executor logs
    that as a FATAL "Exception in 'timers' callback" with a traceback although the node then
    exits 0. Returns whether a stop was asked for.
    """
    requested: list[int] = []

    def request(signum: int, frame: object) -> None:
        if requested:
            raise KeyboardInterrupt
        requested.append(signum)

    signal.signal(signal.SIGINT, request)
    signal.signal(signal.SIGTERM, request)
    return lambda: bool(requested)


def spin_events(*nodes, until: Callable[[], bool] | None = None) -> None:
    """Spin ``nodes`` with rclpy's EventsExecutor until SIGINT/SIGTERM or shutdown.

    The EventsExecutor dispatches callbacks from C++ at a fraction of the
    SingleThreadedExecutor's per-message cost (which rebuilds its wait set in Python on
    every wake-up, so its cost grows with the number of nodes and entities: a container of
    100 controllers spent ~4 ms per message there). Its ``spin()`` never returns to Python, so signals would not be
    handled; short ``spin_once`` calls do return. Use with ``run_node(own_signals=True)``:
    SIGINT and SIGTERM end the spin between callbacks (``stop_on_signals``).
    With ``until``, spinning ends when it returns True (asked between callbacks) and the
    caller handles signals itself: the recorder also stops when its episode is written.
    """
    from rclpy.experimental import EventsExecutor
    if until is None:
        until = stop_on_signals()
    context = nodes[0].context
    executor = EventsExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    try:
        while context.ok() and not until():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()
