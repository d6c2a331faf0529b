"""The Jazzy ``main()`` shape shared by every node executable."""

from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import os
import re
import signal
import socket
import sys
import threading
import traceback
from collections.abc import Callable, Iterable, Iterator

import rclpy
import rclpy.parameter
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException

from cf_core.parameters import ParameterError

# How long a node's DDS teardown (destroy_node, shutdown) may take once its work is done.
# It takes milliseconds; it has hung inside rcl_node_fini with the GIL held (CI, stops 22
# and 30), where no Python code can run again, and a bridge with ~250 endpoints under load
# took longer than 15 s (docs/PERFORMANCE.md). Past the limit the process ends without it.
TEARDOWN_LIMIT_S = 5.0
# A teardown stuck in C with the GIL held leaves the Python watchdog no way to run; the
# native dump and exit come this much later, when no Python frame can change any more.
TEARDOWN_GIL_GRACE_S = 2.0
# after the native stack dump, the time its lines get to reach stderr before the exit
TEARDOWN_EXIT_AFTER_DUMP_S = 0.5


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
    return rclpy.create_node(
        f"_cf_participant_keeper_{os.getpid()}",
        enable_rosout=False,
        start_parameter_services=False,
        parameter_overrides=[
            rclpy.parameter.Parameter("start_type_description_service", value=False)
        ],
    )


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
        if match is not None:
            removed += unlink_files((f"/dev/shm/{match[1]}", target))
    return removed


def unlink_files(paths: Iterable[str]) -> int:
    """Unlink each of ``paths`` that still exists; how many were."""
    removed = 0
    for path in paths:
        try:
            os.unlink(path)
            removed += 1
        except FileNotFoundError:
            pass
    return removed


SHM_PREFIX = "/dev/shm/fastrtps_"


def shm_files_in_use() -> set[str]:
    """The Fast DDS shared-memory files some live process has open or mapped."""
    used: set[str] = set()
    for pid in (p for p in os.listdir("/proc") if p.isdigit()):
        try:
            for descriptor in os.listdir(f"/proc/{pid}/fd"):
                target = os.readlink(f"/proc/{pid}/fd/{descriptor}")
                if target.startswith(SHM_PREFIX):
                    used.add(target)
            with open(f"/proc/{pid}/maps") as maps:
                used.update(line.split()[-1] for line in maps if SHM_PREFIX in line)
        except OSError:  # the process ended, or is not ours to read
            continue
    return used


SHM_PORT = re.compile(r"/dev/shm/fastrtps_port(\d+)(?:_el)?")
# Fast DDS's port numbers (the RTPS well-known ports, which its shared-memory ports reuse):
# domain d owns [7400 + 250 d, 7400 + 250 (d + 1))
DOMAIN_PORT_BASE, DOMAIN_PORT_GAIN = 7400, 250


def port_domain(path: str) -> int | None:
    """The ROS domain a Fast DDS shared-memory port file belongs to (None: not a port
    file, or a port outside every domain's range)."""
    match = SHM_PORT.fullmatch(path)
    if match is None or int(match[1]) < DOMAIN_PORT_BASE:
        return None
    return (int(match[1]) - DOMAIN_PORT_BASE) // DOMAIN_PORT_GAIN


@contextlib.contextmanager
def domain_if_free(domain: int) -> Iterator[bool]:
    """Hold ``domain``'s ``domain_coordinator`` reservation for the block when nobody
    holds it (True), else do nothing (False): while it is held, no graph can be given the
    domain, so no participant of it can start."""
    from domain_coordinator.impl import PORT_BASE

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as reservation:
        try:
            reservation.bind(("", PORT_BASE + domain))
        except OSError:
            yield False
            return
        yield True


def remove_stale_shm_files(own_domain: int | None = None) -> int:
    """Remove the Fast DDS shared-memory files (segments, ports and their lock files) that
    no live process has open or mapped: what killed processes leave. A new participant
    that gets such a port can stall in its creation (seen: one controller process of 25
    never came up, until these were gone). Returns how many files were removed.

    Safe beside other sessions (test workers) starting participants: the files are listed
    before the scan of what is in use, so a file made meanwhile is not touched (a segment
    is made open, with its participant's random name); a port file goes only while its
    domain is reserved by nobody (held here while it goes) or is ``own_domain``, the
    caller's own, where nothing else starts; a port outside every domain's range stays.
    """
    import glob

    candidates = glob.glob(SHM_PREFIX + "*")  # first: what appears later is not stale
    used = shm_files_in_use()

    def in_use(path: str) -> bool:
        base = path.removesuffix("_el")  # a file and its lock file go together
        return base in used or base + "_el" in used

    segments: list[str] = []  # random names: nobody else's to take
    ports: dict[int, list[str]] = {}
    for path in (path for path in candidates if not in_use(path)):
        if SHM_PORT.fullmatch(path) is None:
            segments.append(path)
        elif (domain := port_domain(path)) is not None:
            ports.setdefault(domain, []).append(path)
    removed = unlink_files(segments)
    for domain, paths in ports.items():
        with domain_if_free(domain) as free:
            if free or domain == own_domain:
                removed += unlink_files(paths)
    return removed


def run_node(
    make_and_spin: Callable[[], None],
    name: str,
    own_signals: bool = False,
    exit_process: bool = True,
) -> int:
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
    code: int | None = None  # None in the finally: an unexpected exception is on its way
    try:
        if own_signals:
            # before the node exists: one that inherited SIGINT as ignored (a background job
            # of a non-interactive shell) would otherwise lose a SIGINT sent once it shows in
            # the graph and before it spins (seen under load: a controller never stopped)
            interrupt_on_signals()
        make_and_spin()
        code = 0
    except (ParameterError, ParameterException, NodeFailure) as error:
        # ParameterException: rclpy's own checks (type, range in the descriptor)
        print(f"{name}: error: {error}", file=sys.stderr)
        code = exit_status(error)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        limit_teardown(code)
        if keeper is None:
            rclpy.try_shutdown()
        cancel_teardown_limit()
        if profiler is not None and profile_dir:
            profiler.disable()
            os.makedirs(profile_dir, exist_ok=True)
            profiler.dump_stats(os.path.join(profile_dir, f"{name}-{os.getpid()}.prof"))
    assert code is not None  # an unexpected exception would have left by now
    if keeper is not None:
        remove_own_shm_segments()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)  # the participant goes with the process (participant_keeper)
    return code


def exit_status(error: BaseException | None) -> int:
    """The process's exit status for a node whose work ended with ``error`` (None: done).

    0 when done or stopped (SIGINT, SIGTERM, an external shutdown), 2 for a configuration
    error, 1 for anything else: a ``NodeFailure`` or an unexpected exception."""
    if error is None or isinstance(error, (KeyboardInterrupt, ExternalShutdownException)):
        return 0
    if isinstance(error, (ParameterError, ParameterException)):
        return 2
    return 1


def limit_teardown(status: int | None = None) -> None:
    """From now on the process ends within ``TEARDOWN_LIMIT_S``: call it when a node's work
    is done, before ``destroy_node``. A teardown still running at the limit prints every
    thread's stack ("Timeout (0:00:05)! ...") and the process ends with the work's status
    (``status``; by default ``exit_status`` of the exception being handled, so call it in
    the ``finally`` after the work), without finishing the teardown. Its peers then drop its
    endpoints when its lease expires.

    Two watchdogs. A Python thread (``TeardownWatchdog``) acts at the limit while the
    teardown runs Python or waits in C without the GIL: it reads the frames under the GIL,
    so they cannot change under it. faulthandler's native ``dump_traceback_later`` must not
    do that job: its thread reads the frames without the GIL, and CPython 3.11 segfaults
    when they change meanwhile (a bridge whose teardown ran past the limit on a loaded CI
    machine died of SIGSEGV). A hang in C with the GIL held (seen in ``rcl_node_fini``)
    leaves the Python thread no turn; there the native dump runs ``TEARDOWN_GIL_GRACE_S``
    later, when no frame can change, and a POSIX timer calls ``_exit(status)`` on a thread
    of its own (``ExitTimer``). Calling it again restarts the limit;
    ``cancel_teardown_limit`` ends it.
    """
    if status is None:
        status = exit_status(sys.exc_info()[1])
    sys.stdout.flush()  # what the node printed survives an exit that skips Python's
    sys.stderr.flush()
    TEARDOWN_WATCHDOG.arm(TEARDOWN_LIMIT_S, status)
    native_after = TEARDOWN_LIMIT_S + TEARDOWN_GIL_GRACE_S
    faulthandler.dump_traceback_later(native_after, exit=False)
    EXIT_TIMER.arm(native_after + TEARDOWN_EXIT_AFTER_DUMP_S, status)


def cancel_teardown_limit() -> None:
    """The teardown is over: none of its stack dumps nor its exit will happen."""
    TEARDOWN_WATCHDOG.disarm()
    faulthandler.cancel_dump_traceback_later()
    EXIT_TIMER.disarm()


def timeout_banner(after_s: float) -> str:
    """faulthandler's first line of a timed-out dump ("Timeout (0:00:05)!"), which the logs
    of either watchdog start with."""
    whole = int(after_s)
    return f"Timeout ({whole // 3600}:{whole // 60 % 60:02d}:{whole % 60:02d})!"


class TeardownWatchdog:
    """A Python thread that, unless disarmed first, prints every thread's stack and ends
    the process with ``os._exit(status)`` ``after_s`` seconds after ``arm``.

    The stacks are read with ``sys._current_frames`` while this thread holds the GIL, the
    safe way; it cannot act while another thread holds the GIL (``limit_teardown``)."""

    def __init__(self) -> None:
        self._cancel: threading.Event | None = None

    def arm(self, after_s: float, status: int) -> None:
        """Start (or restart) the limit."""
        self.disarm()
        cancel = self._cancel = threading.Event()
        threading.Thread(
            target=self._watch,
            args=(cancel, after_s, status),
            name="cf_teardown_watchdog",
            daemon=True,
        ).start()

    def disarm(self) -> None:
        if self._cancel is not None:
            self._cancel.set()
            self._cancel = None

    @staticmethod
    def _watch(cancel: threading.Event, after_s: float, status: int) -> None:
        if cancel.wait(after_s):
            return
        me = threading.get_ident()
        names = {thread.ident: thread.name for thread in threading.enumerate()}
        lines = [f"{timeout_banner(after_s)} the teardown is still running; every thread:\n"]
        for ident, frame in sys._current_frames().items():
            if ident == me:
                continue
            lines.append(f"\nThread 0x{ident:x} ({names.get(ident, '?')}), most recent last:\n")
            lines.extend(traceback.format_stack(frame))
        try:
            sys.stderr.write("".join(lines))
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(status)


TEARDOWN_WATCHDOG = TeardownWatchdog()


class _SigEvent(ctypes.Structure):
    """``struct sigevent`` of Linux (64 bytes) for ``SIGEV_THREAD``: ``function(value)``."""

    _fields_ = [
        ("value", ctypes.c_void_p),  # union sigval: passed to function as its argument
        ("signo", ctypes.c_int),
        ("notify", ctypes.c_int),
        ("function", ctypes.c_void_p),
        ("attributes", ctypes.c_void_p),
        ("padding", ctypes.c_byte * 32),
    ]


class _TimeSpec(ctypes.Structure):
    _fields_ = [("seconds", ctypes.c_long), ("nanoseconds", ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [("interval", _TimeSpec), ("value", _TimeSpec)]


class ExitTimer:
    """A one-shot POSIX timer whose expiry calls libc ``_exit(status)`` on a new thread.

    No Python runs when it fires, so it ends a process whose main thread holds the GIL
    forever. Created on first use; where the platform has no ``timer_create`` it does
    nothing and faulthandler's stack dump is all a hang gets."""

    SIGEV_THREAD = 2
    CLOCK_MONOTONIC = 1

    def __init__(self) -> None:
        self._libc: ctypes.CDLL | None = None
        self._timer = ctypes.c_void_p()
        self._status: int | None = None

    def _create(self, status: int) -> bool:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            exit_now = ctypes.cast(libc._exit, ctypes.c_void_p).value
            event = _SigEvent(value=status, notify=self.SIGEV_THREAD, function=exit_now)
            if libc.timer_create(
                self.CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(self._timer)
            ):
                return False
        except (OSError, AttributeError):
            return False
        self._libc, self._status = libc, status
        return True

    def arm(self, after_s: float, status: int) -> None:
        """``_exit(status)`` in ``after_s`` seconds, unless disarmed or armed again first."""
        if self._libc is not None and self._status != status:
            self._libc.timer_delete(self._timer)  # the status is fixed when the timer is made
            self._libc = None
        if self._libc is None and not self._create(status):
            return
        whole = int(after_s)
        self._set(whole, int((after_s - whole) * 1e9))

    def disarm(self) -> None:
        if self._libc is not None:
            self._set(0, 0)

    def _set(self, seconds: int, nanoseconds: int) -> None:
        assert self._libc is not None
        spec = _ITimerSpec(value=_TimeSpec(seconds, nanoseconds))
        self._libc.timer_settime(self._timer, 0, ctypes.byref(spec), None)


EXIT_TIMER = ExitTimer()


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
    100 controllers spent ~4 ms per message there). Its ``spin()`` never returns to Python,
    so signals would not be handled; short ``spin_once`` calls do return. Use with
    ``run_node(own_signals=True)``:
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
