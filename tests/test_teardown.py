"""Ten controllers stopped at once, twenty times, after their bridge has gone: none hangs.

Fast DDS 2.14 could hang for ever destroying a participant while another participant's
endpoints were being removed (gdb: ``destroy_participant`` -> ``set_listener(nullptr)``
waiting on a discovery callback that waits on it; 3 of 60 such rounds before the fix).
Nodes now end without that teardown (``cf_common.process.participant_keeper``); this is
the reproduction, kept as the test. Each process must exit 0 within ``EXIT_WITHIN_S``.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

ROOT = Path(__file__).resolve().parent.parent
INSTALL = ROOT / "ros2_ws" / "install" / "lib"
PARAMS = ROOT / "ros2_ws" / "src" / "cf_bringup" / "config" / "platoon.yaml"
ROUNDS = 20
EXIT_WITHIN_S = 10.0  # the teardown limit is 15 s: a hang shows as a miss, not as exit 1


def start(executable: Path, *arguments: str, log: Path) -> subprocess.Popen:
    return subprocess.Popen([str(executable), "--ros-args", "--params-file", str(PARAMS),
                             *arguments], stdout=open(log, "w"), stderr=subprocess.STDOUT,
                            env=dict(os.environ))


def wait_for_lines(logs: list[Path], text: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(text in log.read_text(errors="replace") for log in logs):
            return
        time.sleep(0.05)
    pytest.fail(f"not every node logged {text!r}")


def test_ten_controllers_stopped_twenty_times_after_their_bridge_never_hang(tmp_path):
    for round_ in range(ROUNDS):
        logs = [tmp_path / f"r{round_}_c{i}.log" for i in range(10)]
        controllers = [start(INSTALL / "cf_controller" / "controller_node",
                             "-r", f"__node:=controller_av_{i}", "-p", f"vehicle_id:=av_{i}",
                             "-p", "stay_after_episode:=true", "-p", "steps:=30", log=log)
                       for i, log in enumerate(logs)]
        try:
            wait_for_lines(logs, "driving av_")
            bridge = subprocess.run(
                [str(INSTALL / "cf_bridge" / "bridge_node"), "--ros-args", "--params-file",
                 str(PARAMS), "-p", "steps:=30", "-p", "wait_for_recorder:=false"],
                capture_output=True, text=True, timeout=120)
            assert bridge.returncode == 0, bridge.stderr[-2000:]
            for process in controllers:
                process.send_signal(signal.SIGINT)
            deadline = time.monotonic() + EXIT_WITHIN_S
            codes = []
            for process, log in zip(controllers, logs):
                try:
                    codes.append(process.wait(timeout=max(0.1, deadline - time.monotonic())))
                except subprocess.TimeoutExpired:
                    pytest.fail(f"round {round_}: a controller did not exit within "
                                f"{EXIT_WITHIN_S:.0f} s of SIGINT:\n{log.read_text()[-2000:]}")
            assert codes == [0] * 10, (round_, codes)
        finally:
            for process in controllers:
                if process.poll() is None:
                    process.kill()
                    process.wait()
