"""Every model parameter reaches every node of a graph in its declared type (issue #25).

For each classical model, every one of its parameters is set away from its default with
``-p MODEL.NAME:=VALUE`` (integer literals for float parameters, ``false`` for a bool), and
the run through the ROS graph (a process per controller, the container, ``ros2 launch``)
must equal the ``--direct`` run: same figures, same parameters reported. The four models
share each graph: one vehicle each (``av_0=bcm,av_1=cfm,av_2=gipps,av_3=idm``), so one
run per way of starting it reads every model's parameters.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from child_process import default_sigint
from test_graph import PATIENT_S

ROOT = Path(__file__).resolve().parent.parent
VALUES = {
    "idm": {
        "max_accel": "2",
        "comfortable_decel": "1.5",
        "time_headway": "2",
        "min_gap": "3",
        "delta": "3",
    },
    "gipps": {
        "max_accel": "2",
        "decel": "4",
        "leader_decel": "3.5",
        "reaction_time": "0.8",
        "min_gap": "3",
    },
    "bcm": {
        "gap_gain": "0.3",
        "speed_gain": "1",
        "time_headway": "2",
        "respect_speed_limit": "false",
        "ttc_guard": "3",
        "guard_gain": "0.5",
        "bilateral_weight": "0.7",
    },
    "cfm": {
        "gap_gain": "0.3",
        "speed_gain": "1",
        "time_headway": "2",
        "respect_speed_limit": "false",
        "ttc_guard": "3",
        "guard_gain": "0.5",
        "bilateral_weight": "0.7",
    },
}
MODELS = sorted(VALUES)
# one vehicle per model, in the platoon's order
ASSIGNMENT = ",".join(f"av_{i}={model}" for i, model in enumerate(MODELS))
RUN = {
    "scenario": "platoon",
    "num_controlled": str(len(MODELS)),
    "steps": "150",
    "seed": "3",
    "leader_profile": "sine",
}


def test_every_parameter_of_every_classical_model_is_listed():
    from cf_core.parameters import specs
    from policies.registry import CLASSICAL_MODELS, MODELS

    assert sorted(VALUES) == sorted(CLASSICAL_MODELS)
    for model, values in VALUES.items():
        declared = specs(MODELS[model].parameters)
        assert sorted(values) == sorted(declared), model
        assert all(str(declared[k][1]).lower() != v for k, v in values.items()), model


def every_model_value() -> dict[str, str]:
    return {f"{model}.{k}": v for model in MODELS for k, v in VALUES[model].items()}


def checked(summary: dict, name: str) -> dict:
    """A run's summary, once it is known to have been driven by its controllers alone (a
    failure here is the run's, so the graph tests' rerun starts it again)."""
    assert summary["fallback_steps"] == 0, (name, summary.get("fallback_events"))
    return summary


def run_py(tmp_path: Path, *extra: str) -> dict:
    summary = tmp_path / f"run{'-'.join(extra)}.json"
    command = [
        sys.executable,
        "scripts/run.py",
        "--controller",
        ASSIGNMENT,
        "--quiet",
        "--summary",
        str(summary),
        *extra,
    ]
    if "--direct" not in extra:  # no answer can miss the wait, however loaded the machine
        command += ["--command-timeout", str(PATIENT_S)]
    for name, value in {**RUN, **every_model_value()}.items():
        command += ["-p", f"{name}:={value}"]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return json.loads(summary.read_text())


def launched(tmp_path: Path) -> dict:
    ros2 = shutil.which("ros2") or str(Path(sys.prefix) / "bin" / "ros2")
    if not Path(ros2).exists():
        if os.environ.get("CF_REQUIRE_ROS2_CLI") == "1":
            pytest.fail("CF_REQUIRE_ROS2_CLI=1 but there is no ros2 command")
        pytest.skip("no ros2 command line here")
    summary = tmp_path / "launch.json"
    arguments = [f"{k}:={v}" for k, v in RUN.items()] + [f"model:={ASSIGNMENT}"]
    arguments += [f"command_timeout_s:={PATIENT_S}"]
    arguments += [f"{k}:={v}" for k, v in every_model_value().items()]
    process = subprocess.Popen(
        [ros2, "launch", "cf_bringup", "graph.launch.py", *arguments, f"summary_path:={summary}"],
        cwd=ROOT,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        preexec_fn=default_sigint,
    )
    try:
        output, _ = process.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        output, _ = process.communicate()
    assert process.returncode == 0, output[-3000:]
    return json.loads(summary.read_text())


def test_model_parameters_reach_the_graph_typed(tmp_path):
    direct = run_py(tmp_path, "--direct")
    assert direct["controller"] == ASSIGNMENT
    runs = {
        "process": checked(run_py(tmp_path), "process"),
        "container": checked(run_py(tmp_path, "--container"), "container"),
        "launch": checked(launched(tmp_path), "launch"),
    }
    for model in MODELS:
        given = direct["params"]["controllers"][model]
        expected = {
            k: (v == "true") if v in ("true", "false") else float(v)
            for k, v in VALUES[model].items()
        }
        assert {k: given[k] for k in expected} == expected, model
        for name, ros in runs.items():
            assert ros["params"]["controllers"][model] == given, (name, model)
    for name, ros in runs.items():  # a step SUMO drove would differ anyway
        assert ros["controller"] == ASSIGNMENT, name
        assert ros["controlled"] == direct["controlled"], name
        assert ros["collisions"] == direct["collisions"], name
