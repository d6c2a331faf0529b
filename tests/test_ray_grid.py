"""The training grid on a Ray cluster (issue 27): ``train_protocol.py --ray-address``.

A real cluster of two Ray nodes on this host (a head and a second node, each one CPU, its
own session so it can be killed as a machine dies), token authentication on, no usage
stats. Tiny train.py runs (a handful of short platoon episodes) stand in for the
protocol's: the same job gives the same weights on the local pool and on Ray, tasks run on
both nodes, and a node killed mid-run leaves its run retried on the other node and
finished from its checkpoint, once. Every process the test starts is ended, also on a
failure.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
import torch

from cf_harness.grid import Job, connect_ray, run_local, run_ray

ROOT = Path(__file__).resolve().parent.parent
RAY = Path(sys.executable).parent / "ray"

pytestmark = pytest.mark.cli


def tiny(episodes: int, steps: int, eval_every: int) -> tuple[str, ...]:
    """train.py's options of a tiny run: platoon episodes, networks 16 wide (a resumable
    checkpoint every 10 episodes, train.py's)."""
    return (
        *("--scenario", "platoon", "--episodes", str(episodes), "--steps", str(steps)),
        *("--eval-every", str(eval_every), "--hidden", "16,16", "--batch-size", "32"),
        *("--train-every", "4", "--quiet"),
    )


SHORT = tiny(12, 100, 4)  # about 2 s of training
LONG = tiny(30, 200, 10)  # about 12 s: a checkpoint at episode 10, long before the end


def train_protocol_main(argv: list[str]) -> int:
    """scripts/train_protocol.py's main, in this process."""
    from in_process import load_script

    return int(load_script("train_protocol").main(argv))


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def session_processes(session: int) -> list[int]:
    """The live processes of a session (a node's: its ``ray start`` was its leader)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rpartition(")")[2].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[3]) == session:
            found.append(int(entry.name))
    return found


def kill_session(session: int) -> None:
    """SIGKILL every process of the session, as a machine that dies: raylet, workers and
    the train.py processes they started, until none is left."""
    deadline = time.monotonic() + 10
    while (pids := session_processes(session)) and time.monotonic() < deadline:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.1)


def train_outs(session: int) -> list[Path]:
    """The --out folders of the train.py processes running in the session."""
    outs = []
    for pid in session_processes(session):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
        except OSError:
            continue
        if any(a.endswith("train.py") for a in argv) and "--out" in argv:
            outs.append(Path(argv[argv.index("--out") + 1]))
    return outs


class Cluster:
    """A head and a second node on this host, ``ray start`` each in its own session. (Ray
    2.60 takes ``--node-ip-address 127.0.0.1`` for this host's routable address, which both
    nodes then register with; the head's GCS listens on every interface, loopback too.)"""

    def __init__(self, temp_dir: Path, env: dict[str, str]) -> None:
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.temp_dir = temp_dir
        self.env = env
        self.sessions: list[int] = []

    def start(self, *options: str) -> int:
        process = subprocess.Popen(
            [str(RAY), "start", *options, "--node-ip-address", "127.0.0.1", "--num-cpus", "1"]
            + ["--object-store-memory", "100000000", "--temp-dir", str(self.temp_dir)],
            env=self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.sessions.append(process.pid)
        output, _ = process.communicate(timeout=120)
        assert process.returncode == 0, output
        return process.pid

    def stop(self) -> None:
        for session in self.sessions:
            kill_session(session)


@pytest.fixture
def cluster(monkeypatch):
    # short: Ray's socket paths under it must stay within the 107 characters of AF_UNIX
    temp_dir = Path(tempfile.mkdtemp(prefix="rg", dir="/tmp"))
    token = secrets.token_hex(32)
    settings = {
        "RAY_USAGE_STATS_ENABLED": "0",
        "RAY_AUTH_MODE": "token",
        "RAY_AUTH_TOKEN": token,
        # a dead node is declared dead within a few seconds, not Ray's default 30 s
        "RAY_health_check_period_ms": "1000",
        "RAY_health_check_timeout_ms": "1000",
        "RAY_health_check_failure_threshold": "3",
    }
    for name, value in settings.items():  # the driver (this process) too
        monkeypatch.setenv(name, value)
    cluster = Cluster(temp_dir, dict(os.environ))
    try:
        cluster.start(
            "--head",
            "--port",
            str(cluster.port),
            "--include-dashboard",
            "false",
            "--disable-usage-stats",
            "--ray-client-server-port",
            str(free_port()),
            "--dashboard-port",
            str(free_port()),
        )
        cluster.start("--address", cluster.address)
        connect_ray(cluster.address)
        import ray

        deadline = time.monotonic() + 60
        while sum(node["Alive"] for node in ray.nodes()) < 2:
            assert time.monotonic() < deadline, "the second node never joined"
            time.sleep(0.5)
        yield cluster
    finally:
        import ray

        ray.shutdown()
        cluster.stop()
        shutil.rmtree(temp_dir, ignore_errors=True)


def weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=False)


def assert_same_weights(first: Path, second: Path) -> None:
    a, b = weights(first), weights(second)
    tensors = [k for k in a if isinstance(a[k], torch.Tensor)]
    assert tensors and sorted(a) == sorted(b)
    for key in tensors:
        assert torch.equal(a[key], b[key]), key


@pytest.mark.slow
def test_grid_on_two_ray_nodes_same_weights_and_a_dead_node_retried(cluster, tmp_path, request):
    import ray

    head = ray.get_runtime_context().get_node_id()
    # a driver without the cluster's token is refused: started now, read at the end
    intruder = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "train_protocol.py"), "--ray-address"]
        + [cluster.address, "--plan", "main", "--runs", str(tmp_path / "intruder")],
        env={**os.environ, "RAY_AUTH_TOKEN": secrets.token_hex(32)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    request.addfinalizer(lambda: (intruder.kill(), intruder.wait()))
    # the same job on the local pool and on Ray; a second one so that both nodes have one
    local = [Job("cfm_dlrl", 1.26, 1, tmp_path / "local" / "s1", SHORT)]
    (local_result,) = run_local(local, workers=1)
    assert local_result.code == 0 and local_result.node == ""
    jobs = [
        Job("cfm_dlrl", 1.26, 1, tmp_path / "ray" / "s1", SHORT),
        Job("cfm_dlrl", 1.26, 2, tmp_path / "ray" / "s2", SHORT),
    ]
    results = list(run_ray(jobs))
    assert [r.name for r in results] == [j.name for j in jobs]
    assert all(r.code == 0 for r in results), results
    assert len({r.node for r in results}) == 2, results  # both nodes ran one
    assert_same_weights(local[0].folder / "best_policy.pt", jobs[0].folder / "best_policy.pt")

    # two longer runs, one per node; the second node dies once its run has a checkpoint
    second = cluster.sessions[1]
    killed: list[Path] = []

    def kill_the_second_node_mid_run() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            for out in train_outs(second):
                if (out / "history.json").exists():  # save_resume writes it last
                    time.sleep(0.3)
                    killed.append(out)
                    kill_session(second)
                    return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_the_second_node_mid_run, daemon=True)
    killer.start()
    jobs = [
        Job("cfm_dlrl", 1.26, 3, tmp_path / "ray" / "s3", LONG),
        Job("cfm_dlrl", 1.26, 4, tmp_path / "ray" / "s4", LONG),
    ]
    results = list(run_ray(jobs))
    killer.join(timeout=10)
    assert len(killed) == 1, "no run of the second node was killed mid-run"
    assert [r.name for r in results] == [j.name for j in jobs]  # once each, never twice
    assert all(r.code == 0 for r in results), results
    assert {r.node for r in results} == {head}, results  # the retry ran on the head
    log = (killed[0] / "train.log").read_text()
    assert log.count("resuming") == 1 and "after episode 10" in log, log
    assert log.count("trained cfm_dlrl") == 1, log  # the killed try never finished
    episodes = [
        int(line.split(",")[0]) for line in (killed[0] / "log.csv").read_text().splitlines()[1:]
    ]
    assert episodes == list(range(1, len(episodes) + 1)), episodes
    for job in jobs:
        assert (job.folder / "best_policy.pt").exists()
    _, refused = intruder.communicate(timeout=60)
    assert intruder.returncode == 2, refused
    assert refused.strip().splitlines() == [
        f"train_protocol.py: error: no Ray cluster at {cluster.address} (token refused: "
        "RAY_AUTH_MODE=token and the cluster's token in RAY_AUTH_TOKEN or ~/.ray/auth_token)"
    ], refused
    assert not (tmp_path / "intruder").exists()


def test_unreachable_address_one_line_exit_2(tmp_path, capsys):
    port = free_port()  # nothing listens on it
    started = time.monotonic()
    code = train_protocol_main(
        ["--ray-address", f"127.0.0.1:{port}", "--plan", "main", "--runs", str(tmp_path / "r")]
    )
    assert code == 2 and time.monotonic() - started < 30
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [
        f"train_protocol.py: error: no Ray cluster at 127.0.0.1:{port} (Connection refused)"
    ], lines
    assert not (tmp_path / "r").exists()


def test_silent_address_gives_up_on_its_timer_one_line_exit_2(tmp_path):
    """An address that accepts connections but never speaks Ray: the driver gives up when
    its own timer (``--ray-timeout``, here 3 s) runs out, in one line, exit 2; the
    subprocess's timeout is only the guard against a hang."""
    with socket.socket() as silent:  # accepts connections, never speaks Ray
        silent.bind(("127.0.0.1", 0))
        silent.listen(16)
        address = f"127.0.0.1:{silent.getsockname()[1]}"
        result = subprocess.run(
            [sys.executable, str(ROOT / "scripts" / "train_protocol.py"), "--ray-address"]
            + [address, "--ray-timeout", "3", "--plan", "main", "--runs", str(tmp_path / "r")],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "RAY_USAGE_STATS_ENABLED": "0"},
        )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"train_protocol.py: error: no Ray cluster at {address} (no answer in 3 s)"
    ], result.stderr
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("timeout", ["0", "-1", "nan"])
def test_a_timeout_not_above_0_one_line_exit_2(tmp_path, capsys, timeout):
    code = train_protocol_main(
        ["--ray-address", "auto", "--ray-timeout", timeout, "--runs", str(tmp_path / "r")]
    )
    assert code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == ["train_protocol.py: error: --ray-timeout must be above 0"], lines
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("address", ["nope", "host:", ":6379", "host:70000", "local"])
def test_bad_address_one_line_exit_2(tmp_path, capsys, address):
    code = train_protocol_main(["--ray-address", address, "--runs", str(tmp_path / "r")])
    assert code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [
        f"train_protocol.py: error: --ray-address wants auto or HOST:PORT, got '{address}'"
    ], lines


def test_ray_is_imported_only_with_the_option():
    program = (
        "import importlib.util, sys\n"
        "spec = importlib.util.spec_from_file_location('tp', 'scripts/train_protocol.py')\n"
        "module = importlib.util.module_from_spec(spec)\n"
        "sys.modules['tp'] = module\n"
        "spec.loader.exec_module(module)\n"
        "assert module.main(['--ray-address', 'nope']) == 2\n"
        "print('ray' in sys.modules)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", program],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"
