"""Ten controllers stopped at once, round after round, after their bridge has gone: each ends.

Fast DDS 2.14 could hang for ever destroying a participant while another participant's
endpoints were being removed (gdb: ``destroy_participant`` -> ``set_listener(nullptr)``
waiting on a discovery callback that waits on it; 3 of 60 such rounds before the fix).
Nodes now end without that teardown (``cf_common.process.participant_keeper``); this is
the reproduction, kept as the test. Each process must exit 0 within ``EXIT_WITHIN_S``.
A controller still missed its exit in CI at stop 30 (1 of 200; where is not known):
past ``TEARDOWN_LIMIT_S`` the process prints its stacks and ends with its work's status
(``cf_common.process.limit_teardown``); the test counts such cuts and prints them.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

from hypothesis_profiles import rounds

pytest.importorskip("rclpy")

ROOT = Path(__file__).resolve().parent.parent
INSTALL = ROOT / "ros2_ws" / "install" / "lib"
PARAMS = ROOT / "ros2_ws" / "src" / "cf_bringup" / "config" / "platoon.yaml"
# 3 rounds by default (~30 s); the soak profile gives the reproduction's 20 (docs/GUIDE.md)
ROUNDS = rounds(default=3, soak=20)
EXIT_WITHIN_S = 10.0  # the teardown limit (5 s) and its exit fit inside it, with room


def start(executable: Path, *arguments: str, log: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [str(executable), "--ros-args", "--params-file", str(PARAMS), *arguments],
        stdout=open(log, "w"),
        stderr=subprocess.STDOUT,
        env=dict(os.environ),
    )


def wait_for_lines(logs: list[Path], text: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(text in log.read_text(errors="replace") for log in logs):
            return
        time.sleep(0.05)
    pytest.fail(f"not every node logged {text!r}")


def stacks(process: subprocess.Popen, log: Path, folder: Path) -> str:
    """Where a hung process is: its native stacks from gdb if there is one (a hang inside
    DDS holds the GIL, where only gdb sees it), then every thread's Python stack (SIGUSR1:
    faulthandler, ``cf_common.process.run_node``) at the end of its log."""
    native = ""
    if shutil.which("gdb"):
        result = subprocess.run(
            ["gdb", "-p", str(process.pid), "-batch", "-ex", "thread apply all bt"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        (folder / "gdb.txt").write_text(result.stdout + result.stderr)
        frames = [line for line in result.stdout.splitlines() if line.startswith(("Thread", "#"))]
        native = "\n".join(frames)[-6000:]
    process.send_signal(signal.SIGUSR1)
    time.sleep(1.0)
    return f"{log.read_text(errors='replace')[-6000:]}\nnative stacks:\n{native}"


@pytest.mark.slow
def test_ten_controllers_stopped_after_their_bridge_end_with_status_0(tmp_path):
    cut: list[str] = []  # the logs of teardowns ended at the limit
    for round_ in range(ROUNDS):
        logs = [tmp_path / f"r{round_}_c{i}.log" for i in range(10)]
        controllers = [
            start(
                INSTALL / "cf_controller" / "controller_node",
                "-r",
                f"__node:=controller_av_{i}",
                "-p",
                f"vehicle_id:=av_{i}",
                "-p",
                "stay_after_episode:=true",
                "-p",
                "steps:=30",
                log=log,
            )
            for i, log in enumerate(logs)
        ]
        try:
            wait_for_lines(logs, "driving av_")
            bridge = subprocess.run(
                [
                    str(INSTALL / "cf_bridge" / "bridge_node"),
                    "--ros-args",
                    "--params-file",
                    str(PARAMS),
                    "-p",
                    "steps:=30",
                    "-p",
                    "wait_for_recorder:=false",
                ],
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert bridge.returncode == 0, bridge.stderr[-2000:]
            for process in controllers:
                process.send_signal(signal.SIGINT)
            deadline = time.monotonic() + EXIT_WITHIN_S
            codes = []
            for process, log in zip(controllers, logs, strict=True):
                try:
                    codes.append(process.wait(timeout=max(0.1, deadline - time.monotonic())))
                except subprocess.TimeoutExpired:
                    pytest.fail(
                        f"round {round_}: a controller did not exit within "
                        f"{EXIT_WITHIN_S:.0f} s of SIGINT:\n{stacks(process, log, tmp_path)}"
                    )
            assert codes == [0] * 10, (round_, codes)
            cut += [log.name for log in logs if "Timeout (" in log.read_text(errors="replace")]
        finally:
            for process in controllers:
                if process.poll() is None:
                    process.kill()
                    process.wait()
    print(f"teardowns ended at the limit: {len(cut)} of {ROUNDS * 10} {cut}")
