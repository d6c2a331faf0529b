"""The torch-free checkpoint reader (policies/inference/checkpoint_file.py): the arrays
torch.load(weights_only=True) gives, for every shipped checkpoint, and a refusal of anything
else before it builds anything."""

from __future__ import annotations

import io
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


# A small assembler of data.pkl by hand (pickle protocol 2, as torch.save writes), for
# files torch.save would never write.
def const(value) -> bytes:
    """The opcodes that push ``value`` (a plain constant)."""
    stream = io.BytesIO()
    pickler = pickle.Pickler(stream, 2)
    pickler.fast = True  # no memo opcodes
    pickler.dump(value)
    return stream.getvalue()[2:-1]  # without the protocol header and STOP


def global_(module: str, name: str) -> bytes:
    return b"c" + module.encode() + b"\n" + name.encode() + b"\n"


ORDERED = global_("collections", "OrderedDict") + b")R"
REBUILD = global_("torch._utils", "_rebuild_tensor_v2")


def storage(key: str, count: int, build: bytes = b"") -> bytes:
    kind = global_("torch", "FloatStorage") + build
    return b"(" + const("storage") + kind + const(key) + const("cpu") + const(count) + b"tQ"


def tensor(source: bytes, offset, size, stride, metadata: bytes = b"") -> bytes:
    arguments = const(offset) + const(size) + const(stride) + const(False) + ORDERED + metadata
    return REBUILD + b"(" + source + arguments + b"tR"


def crafted(path: Path, entries: bytes, floats: int = 4, compress: bool = False) -> Path:
    """A torch-style zip: an OrderedDict of ``entries`` (key and value opcodes) and one
    storage ``0`` of ``floats`` float32 values."""
    pickled = b"\x80\x02" + ORDERED + b"(" + entries + b"u."
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", method) as archive:
        archive.writestr("x/data.pkl", pickled)
        archive.writestr("x/byteorder", "little")
        archive.writestr("x/version", "3\n")
        archive.writestr("x/data/0", np.arange(floats, dtype="<f4").tobytes())
    return path


def test_the_assembler_writes_what_torch_reads(tmp_path):
    path = crafted(tmp_path / "plain.pt", const("w") + tensor(storage("0", 4), 1, (3,), (1,)))
    assert_same_state(path)
    assert read_state(path)["w"].tolist() == [1.0, 2.0, 3.0]


INNER = tensor(storage("0", 4), 0, (2, 2), (2, 1))  # a tensor, not a storage
CRAFTED = {
    # a view of another tensor: its offset would count rows, past the storage's end
    "a view of a tensor": (const("w") + tensor(INNER, 1, (3,), (1,)), "without a storage"),
    "past the end": (const("w") + tensor(storage("0", 4), 2, (3,), (1,)), "past its storage"),
    "a 0-stride giant": (
        const("w") + tensor(storage("0", 4), 0, (10**6, 10**6), (0, 0)),
        "tensors of more than",
    ),
    "bools for ints": (const("w") + tensor(storage("0", 4), 0, (True,), (1,)), "bad size"),
    "a negative size": (const("w") + tensor(storage("0", 4), 0, (-1,), (1,)), "bad size"),
    "a list for a size": (const("w") + tensor(storage("0", 4), 0, [4], [1]), "without a"),
    "a negated view": (
        const("w") + tensor(storage("0", 4), 0, (4,), (1,), const({"neg": True})),
        "conj/neg metadata",
    ),
    "a changed storage type": (
        const("w") + tensor(storage("0", 4, const({"dtype": 1}) + b"b"), 0, (4,), (1,)),
        "AttributeError",
    ),
    "a storage read as two sizes": (
        const("a")
        + tensor(storage("0", 4), 0, (4,), (1,))
        + const("b")
        + tensor(storage("0", 2), 0, (2,), (1,)),
        "two types",
    ),
    "too few arguments": (const("w") + REBUILD + b"(" + storage("0", 4) + b"tR", "TypeError"),
    "an unhashable key": (b"]" + const(1), "TypeError"),
}


@pytest.mark.parametrize("case", sorted(CRAFTED))
def test_crafted_files_are_refused_in_one_line(tmp_path, case):
    entries, reason = CRAFTED[case]
    with pytest.raises(CheckpointError, match=reason) as refused:
        read_state(crafted(tmp_path / "crafted.pt", entries))
    assert "\n" not in str(refused.value)


def test_a_compressed_member_is_refused_before_it_is_inflated(tmp_path):
    path = crafted(tmp_path / "z.pt", const("w") + tensor(storage("0", 4), 0, (4,), (1,)), 4, True)
    with pytest.raises(CheckpointError, match="compressed or encrypted"):
        read_state(path)


def test_a_file_that_rewrites_the_rebuild_function_leaves_later_loads_alone(tmp_path):
    """BUILD on the rebuild function would set its attributes (its defaults) for every
    later load in the process: refused, and a shipped checkpoint still reads."""
    poison = REBUILD + const((None, {"__defaults__": ()})) + b"b0"
    with pytest.raises(CheckpointError):
        read_state(crafted(tmp_path / "poison.pt", poison))
    assert_same_state(SHIPPED[0])


@pytest.mark.parametrize(
    "change, reason",
    [
        (lambda s: s.update({"body.x.weight": s["body.0.weight"]}), "ValueError"),
        (lambda s: s.update({"body.0.weight": torch.zeros(3, 3, 3)}), "AssertionError"),
    ],
)
def test_an_actor_whose_layers_do_not_fit_is_refused_in_one_line(tmp_path, change, reason):
    from cf_core.parameters import ParameterError
    from policies.inference.policy import load_policy

    source = ROOT / "policies" / "checkpoints" / "bcm_dlrl_h1.26.pt"
    state = torch.load(source, weights_only=True)
    change(state)
    path = tmp_path / "odd.pt"
    torch.save(state, path)
    path.with_suffix(".json").write_bytes(source.with_suffix(".json").read_bytes())
    with pytest.raises(
        ParameterError, match=f"not an actor checkpoint of this project \\({reason}"
    ):
        load_policy(path)
