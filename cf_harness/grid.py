"""A grid of training runs, each ``scripts/train.py ... --out FOLDER`` in its own process,
run by a local thread pool or by a Ray cluster (``scripts/train_protocol.py --ray-address``).

A run is resumable: its folder, once it exists, is continued from its ``resume.pt``. The
same command runs either way, so a run gives the same weights on the pool and on Ray. On
Ray each run is one task of one CPU that Ray retries (``max_retries``) when its worker or
node dies; the retry continues the run from its folder's last checkpoint, which is why the
folders must be on storage every node sees at the same path (NFS, a shared disk). Results
come back one per job, in the jobs' order, whatever order they finish in. Ray is imported
only by the functions that use it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

from cf_harness.training.config import TrainConfig
from cf_harness.training.curves import Flatness, run_flatness

ROOT = Path(__file__).resolve().parent.parent
TRAIN = ROOT / "scripts" / "train.py"
# Ray's default for tasks: a run is retried this often when its worker or node dies
MAX_RETRIES = 3
# how long connecting to a cluster may take before the command gives up
CONNECT_TIMEOUT_S = 20.0
# ``until_flat``: a run whose validation curve has not flattened goes on this many episodes
# (of 3600 steps: 108k environment steps and, one update per step, 108k updates) at a time
CONTINUE_EPISODES = 30


@dataclass(frozen=True)
class Job:
    """One run of the grid: train.py's agent, headway and seed, its folder and the rest of
    its options (a recipe's)."""

    agent: str
    headway: float
    seed: int
    folder: Path
    options: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return f"{self.agent} {self.headway:.2f} s seed {self.seed}"

    def option(self, flag: str, default: int) -> int:
        """The last value of the integer train.py option ``flag`` (``default`` without)."""
        values = [self.options[i + 1] for i, o in enumerate(self.options[:-1]) if o == flag]
        return int(values[-1]) if values else default

    def with_episodes(self, episodes: int) -> Job:
        """The same run with a budget of ``episodes`` (train.py continues its folder)."""
        kept: list[str] = []
        options = iter(self.options)
        for option in options:
            if option == "--episodes":
                next(options, None)
            else:
                kept.append(option)
        return replace(self, options=(*kept, "--episodes", str(episodes)))

    def command(self) -> list[str]:
        """The train.py command line, with this interpreter."""
        return [
            sys.executable,
            str(TRAIN),
            "--agent",
            self.agent,
            "--target-headway",
            str(self.headway),
            "--seed",
            str(self.seed),
            "--out",
            str(self.folder),
            *self.options,
        ]


@dataclass(frozen=True)
class Result:
    """How a job ended: train.py's exit code (-1: it never ended, ``error`` says why), its
    wall time, and where it ran (the host, the process that started train.py, the Ray node
    id; "" on the local pool)."""

    name: str
    code: int
    wall_s: float
    host: str
    pid: int
    node: str = ""
    error: str = ""


def train(job: Job) -> Result:
    """Run one job (resumed if its folder holds a checkpoint); its log is the folder's
    train.log, appended to, so a resumed run's log shows each start."""
    job.folder.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with open(job.folder / "train.log", "a") as log:
        code = subprocess.run(
            job.command(), cwd=ROOT, stdout=log, stderr=subprocess.STDOUT
        ).returncode
    return Result(job.name, code, time.perf_counter() - started, socket.gethostname(), os.getpid())


def run_local(jobs: Sequence[Job], workers: int) -> Iterator[Result]:
    """Every job on this machine, ``workers`` at a time, results in the jobs' order."""
    if workers < 1:
        raise ValueError("workers must be at least 1")
    with ThreadPoolExecutor(workers) as pool:
        yield from pool.map(train, jobs)


class ClusterError(Exception):
    """No Ray cluster to hand the grid to (one line: what was tried and why it failed)."""


def split_address(address: str) -> tuple[str, int]:
    """``HOST:PORT`` as (host, port); ValueError for anything else."""
    host, colon, port = address.rpartition(":")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--ray-address wants auto or HOST:PORT, got '{address}'")
    return host.strip("[]"), int(port)


@contextlib.contextmanager
def _stderr_aside() -> Iterator[tuple[int, int]]:
    """Ray's own logs of a connection attempt (its C++ core writes to fd 2) go to a scratch
    file; yields a copy of the real stderr, for what must still be said, and the scratch
    file's descriptor, to read what Ray said."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as scratch:
        os.dup2(scratch.fileno(), 2)
        try:
            yield saved, scratch.fileno()
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)


def connect_ray(
    address: str, prog: str = "train_protocol.py", timeout_s: float = CONNECT_TIMEOUT_S
) -> None:
    """Connect this process, as a driver, to the running cluster at ``address`` (``auto``:
    the one on this machine) and never start one. ClusterError if there is none; if the
    address answers but no cluster does within ``timeout_s``, the process ends with exit
    code 2 and one line ``PROG: error: no Ray cluster at ADDRESS (...)`` on stderr."""
    if address != "auto":
        host, port = split_address(address)
        try:
            socket.create_connection((host, port), timeout=5.0).close()
        except OSError as error:
            raise ClusterError(
                f"no Ray cluster at {address} ({error.strerror or error or 'no answer'})"
            ) from None
    import ray

    with _stderr_aside() as (stderr, said):

        def give_up() -> None:
            reason = f"no answer in {timeout_s:g} s"
            if b"InvalidAuthToken" in os.pread(said, 1 << 20, 0):
                reason = (
                    "token refused: RAY_AUTH_MODE=token and the cluster's token in "
                    "RAY_AUTH_TOKEN or ~/.ray/auth_token"
                )
            line = f"{prog}: error: no Ray cluster at {address} ({reason})\n"
            os.write(stderr, line.encode())
            os._exit(2)

        watchdog = threading.Timer(timeout_s, give_up)
        watchdog.daemon = True
        watchdog.start()
        try:
            ray.init(address=address, log_to_driver=False, logging_level=logging.ERROR)
        except (ConnectionError, RuntimeError, ValueError, ray.exceptions.RayError) as error:
            text = str(error).strip()
            reason = text.splitlines()[0] if text else type(error).__name__
            raise ClusterError(f"no Ray cluster at {address} ({reason})") from None
        finally:
            watchdog.cancel()


def _ray_train(job: Job) -> Result:
    """``train`` as a Ray task: the result also names the node it ran on."""
    import ray

    return replace(train(job), node=ray.get_runtime_context().get_node_id())


def run_ray(jobs: Sequence[Job], max_retries: int = MAX_RETRIES) -> Iterator[Result]:
    """Every job as one Ray task of one CPU on the cluster ``connect_ray`` joined, retried
    up to ``max_retries`` times when its worker or node dies; results in the jobs' order (a
    job whose every try died: code -1 and Ray's reason)."""
    import ray

    task = ray.remote(num_cpus=1, max_retries=max_retries)(_ray_train)
    pending = [task.remote(job) for job in jobs]
    for job, reference in zip(jobs, pending, strict=True):
        try:
            yield ray.get(reference)
        except ray.exceptions.RayError as error:
            reason = str(error).strip().splitlines()[0] if str(error).strip() else "died"
            yield Result(job.name, -1, 0.0, "", 0, error=reason)


def run_grid(
    jobs: Sequence[Job],
    workers: int = 1,
    ray_address: str | None = None,
    ray_timeout_s: float = CONNECT_TIMEOUT_S,
) -> Iterable[Result]:
    """The jobs on the local pool (``workers`` at a time) or, with ``ray_address``, on that
    Ray cluster (``connect_ray`` waiting up to ``ray_timeout_s`` for it); one result per job,
    in the jobs' order."""
    if ray_address is None:
        return run_local(jobs, workers)
    connect_ray(ray_address, timeout_s=ray_timeout_s)
    return run_ray(jobs)


def until_flat(
    jobs: Sequence[Job],
    run: Callable[[Sequence[Job]], Iterable[Result]],
    max_episodes: int,
    flatness: Callable[[Path], Flatness | None] = run_flatness,
    step_episodes: int = CONTINUE_EPISODES,
    say: Callable[[str], None] = print,
) -> list[Result]:
    """Run ``jobs`` with ``run`` (``run_grid``'s pool or cluster), then continue every run
    that finished but whose validation curve has not flattened (``flatness``, the rule of
    ``cf_harness.training.curves``) by ``step_episodes`` episodes at a time, until it is flat
    or its budget is ``max_episodes``; each continuation resumes its folder. A run already
    trained past its options' budget (by an earlier call) goes on from where it is. One
    result per job, in the jobs' order, its wall time summed over the rounds; ``say``
    reports each verdict."""
    current = list(jobs)
    final: dict[int, Result] = {}
    pending = list(range(len(jobs)))
    while pending:
        results = list(run([current[i] for i in pending]))
        still: list[int] = []
        for i, result in zip(pending, results, strict=True):
            before = final.get(i)
            final[i] = replace(result, wall_s=result.wall_s + (before.wall_s if before else 0.0))
            if result.code != 0:
                continue
            job = current[i]
            steps = job.option("--steps", TrainConfig.steps)
            verdict = flatness(job.folder)
            if verdict is None:
                continue
            budget = max(job.option("--episodes", TrainConfig.episodes), verdict.env_steps // steps)
            state = (
                f"{job.name}: {verdict.updates} updates, {verdict.env_steps} environment steps; "
                f"last third {verdict.change:+.3f} against spread {verdict.spread:.3f}"
            )
            if verdict.flat:
                say(f"{state}: flat")
            elif budget >= max_episodes:
                say(f"{state}: not flat at the cap of {max_episodes} episodes")
            else:
                more = min(max_episodes, budget + step_episodes)
                say(f"{state}: not flat, continued to {more} episodes")
                current[i] = job.with_episodes(more)
                still.append(i)
        pending = still
    return [final[i] for i in range(len(jobs))]
