"""The run's log: ``log.csv`` (one row per episode) and, when installed, TensorBoard.

The CSV is rewritten whole after every episode with the union of the rows' columns (in
order of first appearance), so a row that adds columns (an evaluation) never breaks it and
an interrupted run leaves a complete file. TensorBoard gets every numeric value but the
episode number, against environment steps.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any


def tensorboard_writer(folder: Path) -> Any:
    """A TensorBoard writer when the tensorboard package is installed, else None (CSV only)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(folder / "tensorboard"))


class RunLog:
    """``write`` after every episode, ``close`` at the end."""

    def __init__(self, folder: Path) -> None:
        self.path = folder / "log.csv"
        self.board = tensorboard_writer(folder)

    def write(self, history: list[dict], env_steps: int) -> None:
        """The CSV of all ``history``; its last row to TensorBoard at ``env_steps``."""
        columns: list[str] = []
        for row in history:
            columns += [k for k in row if k not in columns]
        with self.path.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=columns)
            writer.writeheader()
            writer.writerows(history)
        if self.board is not None:
            for key, value in history[-1].items():
                if isinstance(value, (int, float)) and key != "episode":
                    self.board.add_scalar(key, value, env_steps)

    def close(self) -> None:
        if self.board is not None:
            self.board.close()
