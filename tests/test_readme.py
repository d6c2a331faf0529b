"""The README's command blocks work as written (issue #25).

Every ```bash and ```python block of README.md runs, in order, from a scratch folder that
holds the checkout's files (so ``out/`` and ``plots/`` land there), unless the comment line
just before it says otherwise:

- ``<!-- readme-test: skip: REASON -->``: not run, for the reason given;
- ``<!-- readme-test: background -->``: started, and must end by itself (exit 0) after the
  next block, which is ``while-background`` and runs while it does;
- ``<!-- readme-test: output-of-previous -->`` (a plain block): every line of it is in the
  previous block's output (wall times and rates masked);
- ``<!-- readme-test: python -->``: run with the venv's Python.

The only edit is the ROS domain: ``ROS_DOMAIN_ID=7`` becomes this test session's private
one. A block that uses the ``ros2`` command needs it (``.ci/run`` installs it; without it
the test skips unless ``CF_REQUIRE_ROS2_CLI=1``).
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from child_process import default_sigint

ROOT = Path(__file__).resolve().parent.parent
BLOCK = re.compile(
    r"(?:<!-- readme-test: (?P<mark>[^>]*?) -->\n)?"
    r"```(?P<lang>\w*)\n(?P<body>.*?)```",
    re.S,
)
VARIABLE = re.compile(r"wall [\d.]+ s  \([\d.]+ steps/s\)")
BLOCK_TIMEOUT_S = 300.0


@dataclass
class Block:
    lang: str
    body: str
    mark: str

    @property
    def runnable(self) -> bool:
        return self.lang in ("bash", "python") and not self.mark.startswith("skip")


def readme_blocks() -> list[Block]:
    text = (ROOT / "README.md").read_text()
    return [Block(m["lang"], m["body"], (m["mark"] or "").strip()) for m in BLOCK.finditer(text)]


def test_every_block_is_run_or_skipped_with_a_reason():
    for block in readme_blocks():
        if block.mark.startswith("skip"):
            assert block.mark.partition(":")[2].strip(), f"a skip without a reason: {block}"
        assert block.lang in ("bash", "python", "") or block.mark.startswith("skip"), block


def scratch_checkout(folder: Path) -> Path:
    """A folder whose entries are the checkout's (links), where relative outputs land."""
    for entry in ROOT.iterdir():
        if entry.name not in (".git", "out", "plots"):
            (folder / entry.name).symlink_to(entry)
    return folder


def environment() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.prefix) / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return env


def script(block: Block) -> list[str]:
    body = block.body.replace("ROS_DOMAIN_ID=7", f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}")
    if block.lang == "python":
        return [sys.executable, "-c", body]
    return ["bash", "-e", "-c", body]


def finish(process: subprocess.Popen, timeout: float) -> str:
    try:
        output, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        output, _ = process.communicate()
        pytest.fail(f"a README block did not end within {timeout:.0f} s:\n{output[-3000:]}")
    return output


def start(block: Block, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        script(block),
        cwd=cwd,
        env=environment(),
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        preexec_fn=default_sigint,
    )


def wait_for_graph(log: Path, timeout: float = 120.0) -> None:
    """Until the background block's bridge has started its episode."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if "controllable vehicles" in log.read_text(errors="replace"):
            return
        time.sleep(0.2)
    pytest.fail(f"the background block's graph did not start:\n{log.read_text()[-3000:]}")


@pytest.mark.slow
def test_the_readme_commands_work_as_written(tmp_path):
    blocks = readme_blocks()
    if any("ros2 " in b.body for b in blocks if b.runnable) and not (
        shutil.which("ros2", path=environment()["PATH"])
    ):
        if os.environ.get("CF_REQUIRE_ROS2_CLI") == "1":
            pytest.fail("CF_REQUIRE_ROS2_CLI=1 but there is no ros2 command")
        pytest.skip("the README's ROS blocks need the ros2 command line")
    cwd = scratch_checkout(tmp_path)
    started: list[subprocess.Popen] = []
    try:
        run_blocks(blocks, cwd, tmp_path, started)
    finally:  # a failed block leaves nothing running into the next test
        for process in started:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
    assert (tmp_path / "out" / "quick.json").exists() and (tmp_path / "plots").is_dir()
    assert (tmp_path / "out" / "s.json").exists() and (tmp_path / "out" / "platoon.json").exists()


def run_blocks(
    blocks: list[Block], cwd: Path, tmp_path: Path, started: list[subprocess.Popen]
) -> None:
    """Run the README's blocks in order (the module docstring's rules); every process
    started goes to ``started``."""
    previous_output = ""
    background: tuple[subprocess.Popen, Path] | None = None
    ran = 0
    for index, block in enumerate(blocks):
        if block.mark == "output-of-previous":
            for line in block.body.strip().splitlines():
                assert VARIABLE.sub("wall", line.strip()) in VARIABLE.sub(
                    "wall", previous_output
                ), f"expected output line missing: {line}"
            continue
        if not block.runnable:
            continue
        ran += 1
        if block.mark == "background":
            log = tmp_path / f"block{index}.log"
            process = subprocess.Popen(
                script(block),
                cwd=cwd,
                env=environment(),
                text=True,
                stdout=open(log, "w"),
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=default_sigint,
            )
            started.append(process)
            background = (process, log)
            wait_for_graph(log)
            continue
        process = start(block, cwd)
        started.append(process)
        output = finish(process, BLOCK_TIMEOUT_S)
        assert process.returncode == 0 and "Traceback" not in output, (
            f"README block {index} failed ({process.returncode}):\n{block.body}\n{output[-3000:]}"
        )
        if block.mark == "while-background":
            assert background is not None, "while-background follows a background block"
            process, log = background
            try:
                code = process.wait(timeout=BLOCK_TIMEOUT_S)  # it ends by itself
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                pytest.fail(
                    f"the background block did not end by itself:\n{log.read_text()[-3000:]}"
                )
            assert code == 0, log.read_text()[-3000:]
            background = None
        previous_output = output
    assert ran >= 5 and background is None
