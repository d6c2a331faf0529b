"""The torch-free checkpoint reader (policies/inference/checkpoint_file.py): the arrays
torch.load(weights_only=True) gives, for every shipped checkpoint, and a refusal of anything
else before it builds anything."""

from __future__ import annotations

import pickle
import subprocess
import sys
import zipfile
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
import torch

from policies.inference.checkpoint_file import CheckpointError, read_state

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted((ROOT / "policies" / "checkpoints").rglob("*.pt"))


def assert_same_state(path: Path) -> None:
    expected = torch.load(path, map_location="cpu", weights_only=True)
    got = read_state(path)
    assert list(got) == list(expected)
    for key, tensor in expected.items():
        if isinstance(tensor, torch.Tensor):
            array = tensor.numpy()
            assert got[key].dtype == array.dtype and got[key].shape == array.shape, key
            assert np.array_equal(got[key], array), key
        else:
            assert got[key] == tensor, key


def test_every_shipped_checkpoint_reads_as_torch_reads_it():
    assert len(SHIPPED) >= 20
    for path in SHIPPED:
        assert_same_state(path)


def test_views_dtypes_and_empty_tensors_read_as_torch_reads_them(tmp_path):
    base = torch.arange(24, dtype=torch.float64).reshape(4, 6)
    state = OrderedDict(
        transposed=base.t(),  # a strided view of a shared storage
        column=base[:, 2],
        offset=base[2:, 1:],
        scalar=torch.tensor(3.5),
        half=torch.tensor([1.5, -2.0], dtype=torch.float16),
        long=torch.tensor([1, 2**40], dtype=torch.int64),
        flags=torch.tensor([True, False]),
        empty=torch.zeros((0, 3)),
        number=7,
    )
    path = tmp_path / "views.pt"
    torch.save(state, path)
    assert_same_state(path)


def test_loading_a_policy_imports_no_torch():
    program = (
        "import sys\n"
        "from policies.inference.policy import load_policy\n"
        "policy = load_policy('policies/checkpoints/bcm_dlrl_h1.26.pt')\n"
        "print(len(policy.layers), 'torch' in sys.modules)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", program], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert result.stdout.split() == ["3", "False"], result.stderr


class Call:
    """Unpickled without restriction, it would call ``function(*args)``."""

    def __init__(self, function, *args):
        self.function, self.args = function, args

    def __reduce__(self):
        return (self.function, self.args)


def test_a_hidden_call_is_refused_and_never_runs(tmp_path):
    marker = tmp_path / "code_ran"
    path = tmp_path / "hostile.pt"
    torch.save({"w": torch.ones(2), "x": Call(open, str(marker), "w")}, path)
    with pytest.raises(CheckpointError, match="it names io.open, which"):
        read_state(path)
    assert not marker.exists()


def rewrite_pickle(source: Path, target: Path, change) -> None:
    """A copy of ``source`` whose data.pkl is ``change(bytes)``."""
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        for name in old.namelist():
            data = old.read(name)
            new.writestr(name, change(data) if name.endswith("/data.pkl") else data)


def test_a_view_past_its_storage_is_refused(tmp_path):
    path = tmp_path / "t.pt"
    torch.save({"w": torch.ones(4)}, path)
    # the pickled size (4,) of a 4-element storage becomes (9,): past its end
    bad = tmp_path / "bad.pt"
    rewrite_pickle(path, bad, lambda data: data.replace(b"K\x04\x85", b"K\t\x85", 1))
    with pytest.raises(CheckpointError, match="past its storage"):
        read_state(bad)


@pytest.mark.parametrize(
    "content, reason",
    [
        (b"not a zip at all", "not a torch zip checkpoint"),
        (pickle.dumps({"w": 1.0}), "not a torch zip checkpoint"),
    ],
)
def test_files_that_are_no_torch_checkpoint_are_refused(tmp_path, content, reason):
    path = tmp_path / "x.pt"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match=reason):
        read_state(path)


def test_a_truncated_checkpoint_is_refused(tmp_path):
    path = tmp_path / "cut.pt"
    data = (ROOT / "policies" / "checkpoints" / "bcm_dlrl_h1.26.pt").read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError):
        read_state(path)
