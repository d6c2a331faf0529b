"""The layers hold (pyproject.toml's import-linter contracts) and the check can fail.

The contracts: the harness above the world (``sumo_bridge``) and the science (``policies``),
which never import each other, both above the shared core (``cf_core``); none of them
imports ROS or SUMO's science-free parts; inference never imports training.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("cf_core", "sumo_bridge", "policies", "cf_harness")
LINT = Path(sys.executable).with_name("lint-imports")


def lint(tree: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` over the packages in ``tree`` (found first on its path)."""
    environment = {**os.environ, "PYTHONPATH": str(tree)}
    return subprocess.run(
        [str(LINT), "--no-cache", "--config", str(tree / "pyproject.toml")],
        cwd=tree,
        env=environment,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_the_tree_keeps_every_contract():
    result = lint(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "4 kept, 0 broken" in result.stdout


def test_the_inference_contract_covers_every_module_of_the_science():
    """A new module in policies/ is bound by "inference never imports training" too."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    contract = next(c for c in config["contracts"] if c["name"].startswith("inference"))
    modules = {
        f"policies.{p.stem if p.is_file() else p.name}"
        for p in (ROOT / "policies").iterdir()
        if (p.suffix == ".py" and p.stem != "__init__") or (p / "__init__.py").exists()
    }
    assert set(contract["source_modules"]) == modules - {"policies.learning"}


@pytest.fixture
def tree_copy(tmp_path: Path) -> Path:
    """The four layered packages and the contracts, copied to edit."""
    for package in PACKAGES:
        shutil.copytree(
            ROOT / package,
            tmp_path / package,
            ignore=shutil.ignore_patterns("__pycache__", "checkpoints"),
        )
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


@pytest.mark.parametrize(
    "module, forbidden, broken",
    [
        ("policies/observation.py", "import sumo_bridge.world", "world and science independent"),
        ("sumo_bridge/world.py", "import policies.registry", "world and science independent"),
        ("cf_core/parameters.py", "import cf_harness.experiment", "world and science independent"),
        ("cf_harness/experiment.py", "import rclpy", "no ROS below ros2_ws"),
        ("policies/models/idm.py", "import libsumo", "the science runs without SUMO"),
        (
            "policies/inference/policy.py",
            "from policies.learning import replay",
            "inference never imports training",
        ),
    ],
)
def test_a_forbidden_import_breaks_its_contract(
    tree_copy: Path, module: str, forbidden: str, broken: str
):
    """Even inside a function, the way lazy imports are written here."""
    path = tree_copy / module
    path.write_text(path.read_text() + f"\n\ndef _added():\n    {forbidden}\n")
    result = lint(tree_copy)
    assert result.returncode == 1, result.stdout
    assert f"{broken} BROKEN" in " ".join(result.stdout.split())
    assert "0 broken" not in result.stdout
