"""An actor checkpoint's tensors as numpy arrays, read without importing torch.

A controller node needs only the actor's weights, but ``torch.load`` costs every node the
torch import: about 2 s of CPU and 190 MB of memory each, ten times over for ten learned
controllers. This reads the same file (``torch.save``'s zip: ``data.pkl`` and one raw
storage per tensor) with an unpickler that allows less than
``torch.load(weights_only=True)`` does: an ``OrderedDict``, ``torch._utils._rebuild_tensor_v2``
and the plain storage types, nothing else; any other global, a storage it does not know or a
view outside its storage is a ``CheckpointError`` before anything is built. Tests hold it
equal to ``torch.load(weights_only=True)`` on every shipped checkpoint.
"""

from __future__ import annotations

import collections
import io
import math
import pickle
import zipfile
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

# torch's storage classes (torch/storage.py's legacy names) and their element types
STORAGE_DTYPES = {
    "DoubleStorage": np.float64,
    "FloatStorage": np.float32,
    "HalfStorage": np.float16,
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ShortStorage": np.int16,
    "CharStorage": np.int8,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}


MAX_BYTES = 1 << 28  # all tensors of one file together (actors are a few MB)


class CheckpointError(ValueError):
    """A file that is not a plain tensor checkpoint (one line, what is wrong)."""


class StorageType(NamedTuple):  # a tuple: a pickle's BUILD cannot change it
    """What the pickle's ``torch.FloatStorage`` (etc.) stands for here."""

    dtype: np.dtype


class _Storage(NamedTuple):  # as StorageType
    """A storage read by ``persistent_load``, the only thing a tensor may view."""

    array: np.ndarray


class _Unpickler(pickle.Unpickler):
    """Builds an OrderedDict of arrays, refusing every global it does not list."""

    def __init__(self, data: bytes, archive: zipfile.ZipFile, prefix: str, order: str) -> None:
        super().__init__(io.BytesIO(data))
        self.archive, self.prefix, self.order = archive, prefix, order
        self.storages: dict[str, _Storage] = {}
        self.remaining = MAX_BYTES  # what the file's tensors may still take

    def rebuild_tensor(
        self,
        storage: Any,
        offset: Any,
        size: Any,
        stride: Any,
        requires_grad: Any = False,
        hooks: Any = None,
        metadata: Any = None,
    ) -> np.ndarray:
        """``torch._utils._rebuild_tensor_v2`` for a storage read by ``persistent_load``
        (handed out bound, so a pickle's BUILD cannot alter it): the strided view, bounds
        checked first (``as_strided`` checks none), as an own array."""
        if (
            not isinstance(storage, _Storage)
            or not isinstance(size, tuple)
            or not isinstance(stride, tuple)
        ):
            raise CheckpointError("a tensor without a storage")
        if not (metadata is None or (type(metadata) is dict and not metadata)):
            raise CheckpointError("a tensor with conj/neg metadata")
        array, shape, steps = storage.array, size, stride
        if array.ndim != 1:
            raise CheckpointError("a tensor without a storage")
        if not (
            type(offset) is int
            and 0 <= offset <= array.size
            and len(shape) == len(steps) <= 32
            and all(type(n) is int and 0 <= n <= MAX_BYTES for n in shape)
            and all(type(s) is int and 0 <= s <= MAX_BYTES for s in steps)
        ):
            raise CheckpointError("a tensor with a bad size, stride or offset")
        self.remaining -= math.prod(shape) * array.itemsize
        if self.remaining < 0:
            raise CheckpointError(f"tensors of more than {MAX_BYTES} bytes")
        native = array.dtype.newbyteorder("=")
        if 0 in shape:
            return np.empty(shape, dtype=native)
        last = offset + sum((n - 1) * s for n, s in zip(shape, steps, strict=True))
        if last >= array.size:
            raise CheckpointError("a tensor reaching past its storage")
        view = np.lib.stride_tricks.as_strided(
            array[offset:],
            shape=shape,
            strides=tuple(s * array.itemsize for s in steps),
            writeable=False,
        )
        return np.array(view, dtype=native)

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) == ("collections", "OrderedDict"):
            return collections.OrderedDict
        if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
            return self.rebuild_tensor
        if module == "torch" and name in STORAGE_DTYPES:
            return StorageType(np.dtype(STORAGE_DTYPES[name]))
        raise CheckpointError(f"it names {module}.{name}, which a tensor checkpoint does not")

    def persistent_load(self, pid: Any) -> _Storage:
        if not (
            isinstance(pid, tuple)
            and len(pid) == 5
            and pid[0] == "storage"
            and isinstance(pid[1], StorageType)
            and isinstance(pid[2], str)
            and type(pid[4]) is int
            and pid[4] >= 0
        ):
            raise CheckpointError("a persistent reference that is not a storage")
        _, kind, key, _location, count = pid
        dtype = kind.dtype.newbyteorder(self.order)
        if key in self.storages:  # torch's loaded_storages: one storage, many tensors
            known = self.storages[key].array
            if known.dtype != dtype or known.size != count:
                raise CheckpointError(f"storage {key} referenced as two types")
            return self.storages[key]
        try:
            raw = self.archive.read(f"{self.prefix}data/{key}")
        except KeyError:
            raise CheckpointError(f"storage {key} is missing") from None
        if len(raw) < count * dtype.itemsize:
            raise CheckpointError(f"storage {key} is shorter than its {count} elements")
        self.storages[key] = _Storage(np.frombuffer(raw, dtype=dtype, count=count))
        return self.storages[key]


def read_state(path: str | Path) -> dict[str, Any]:
    """The state dict ``torch.save`` wrote to ``path``, tensors as numpy arrays (their own
    dtype, native byte order); CheckpointError if it holds anything else."""
    try:
        with zipfile.ZipFile(path) as archive:
            if any(
                i.compress_type != zipfile.ZIP_STORED or i.flag_bits & 1 for i in archive.infolist()
            ):
                raise CheckpointError("a compressed or encrypted member (torch.save stores)")
            pickles = [n for n in archive.namelist() if n.endswith("/data.pkl")]
            if len(pickles) != 1:
                raise CheckpointError("not a torch zip checkpoint (no single data.pkl)")
            prefix = pickles[0][: -len("data.pkl")]
            try:
                order = archive.read(f"{prefix}byteorder").decode().strip()
            except KeyError:
                order = "little"  # torch's files before it wrote the byte order
            if order not in ("little", "big"):
                raise CheckpointError(f"unknown byte order {order!r}")
            unpickler = _Unpickler(
                archive.read(pickles[0]), archive, prefix, "<" if order == "little" else ">"
            )
            state = unpickler.load()
    except zipfile.BadZipFile as error:
        raise CheckpointError(f"not a torch zip checkpoint ({error})") from None
    except (CheckpointError, OSError):
        raise
    except Exception as error:  # anything a hostile pickle provokes: TypeError, MemoryError, ...
        raise CheckpointError(f"{type(error).__name__}: {error}") from None
    if not isinstance(state, dict):
        raise CheckpointError("it holds no state dict")
    return dict(state)
