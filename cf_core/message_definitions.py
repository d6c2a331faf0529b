"""The cf_msgs ``.msg`` files as field lists: the one written form of every message contract.

Pure Python (no ROS): the ROS side derives its codec and conversions from these lists
(``cf_common.cdr``), and the hand-written ROS-free types are checked against them
(``cf_core.vehicle_state.check_against``). The parser reads the subset of the ROS 2
interface language the messages use, and rejects the rest by line: ``TYPE NAME`` with
TYPE a primitive, ``string`` (bounded or not), ``Name`` or ``package/Name``, optionally
followed by ``[]``, ``[<=N]`` (sequences) or ``[N]`` (arrays); comments; default values of
primitive fields (``uint32 count 0``: not serialized, kept as ``Field.default`` for the
Python types generated from the lists) and constants ``TYPE NAME=VALUE`` (skipped).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field as dataclass_field
from pathlib import Path
from typing import Any

SOURCE = Path(__file__).resolve().parents[1] / "msgs_schema" / "msg"
PACKAGE = "cf_msgs"

# ROS primitive -> (struct format character, Python type name)
PRIMITIVES = {
    "bool": ("?", "bool"),
    "byte": ("B", "int"),
    "char": ("B", "int"),
    "int8": ("b", "int"),
    "uint8": ("B", "int"),
    "int16": ("h", "int"),
    "uint16": ("H", "int"),
    "int32": ("i", "int"),
    "uint32": ("I", "int"),
    "int64": ("q", "int"),
    "uint64": ("Q", "int"),
    "float32": ("f", "float"),
    "float64": ("d", "float"),
}
_LINE = re.compile(
    r"(?P<type>[A-Za-z][\w/]*)(?P<bound><=\d+)?(?P<array>\[(?:<=)?\d*\])?"
    r"\s+(?P<name>[A-Za-z]\w*)\s*(?P<rest>.*)$"
)


class DefinitionError(ValueError):
    """A .msg line outside the supported subset."""


@dataclass(frozen=True)
class Field:
    """One field of a message: ``type`` is a primitive, ``string`` or ``package/Name``."""

    name: str
    type: str
    array: str | None = None  # None, "[]" for any sequence (bounded or not), "[N]" for arrays
    # the .msg default value of a primitive field (None: none given); not part of the contract
    default: Any = dataclass_field(default=None, compare=False, repr=False)

    @property
    def sequence(self) -> bool:
        return self.array == "[]"

    @property
    def length(self) -> int | None:
        """The element count of a fixed-size array, else None."""
        return int(self.array[1:-1]) if self.array and self.array != "[]" else None

    @property
    def primitive(self) -> bool:
        return self.type in PRIMITIVES

    @property
    def python_type(self) -> str:
        """The Python type of one element: bool, int, float, str, or the message's name."""
        if self.type == "string":
            return "str"
        return PRIMITIVES[self.type][1] if self.primitive else self.type.rsplit("/", 1)[-1]

    def __str__(self) -> str:
        return f"{self.type}{self.array or ''} {self.name}"


def parse(text: str, package: str = PACKAGE, source: str = "<msg>") -> tuple[Field, ...]:
    """The fields of a message definition, in order (``Name`` resolved to ``package/Name``)."""
    fields: list[Field] = []
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        match = _LINE.match(line)
        if match is None or match["type"] == "wstring":
            raise DefinitionError(f"{source}:{number}: unsupported definition {line!r}")
        if match["rest"].startswith("="):
            continue  # a constant: not part of the serialized message
        kind = match["type"]
        if match["bound"] and kind != "string":
            raise DefinitionError(f"{source}:{number}: only strings can be bounded: {line!r}")
        if kind not in PRIMITIVES and kind != "string" and "/" not in kind:
            kind = f"{package}/{kind}"
        array = match["array"]
        if array is not None and (array == "[]" or array.startswith("[<=")):
            array = "[]"
        if any(f.name == match["name"] for f in fields):
            raise DefinitionError(f"{source}:{number}: field {match['name']!r} twice")
        default = _default_value(kind, array, match["rest"].strip(), f"{source}:{number}")
        fields.append(Field(match["name"], kind, array, default))
    return tuple(fields)


def _default_value(kind: str, array: str | None, text: str, where: str) -> Any:
    """The Python value of a primitive field's default (``text``; '' for none)."""
    if not text:
        return None
    if array is not None or kind not in PRIMITIVES:
        raise DefinitionError(f"{where}: defaults are supported for primitive fields only")
    python_type = PRIMITIVES[kind][1]
    try:
        if python_type == "bool":
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError(text)
            return text.lower() in ("true", "1")
        return int(text, 0) if python_type == "int" else float(text)
    except ValueError:
        raise DefinitionError(f"{where}: default {text!r} is not a {kind}") from None


def message_folder(package: str = PACKAGE, installed_first: bool = False) -> Path:
    """The folder of a package's .msg files: this source tree's (cf_msgs only) or an
    installed package's ``share/<package>/msg`` on AMENT_PREFIX_PATH (first when
    ``installed_first``: the definitions the built rclpy types were generated from)."""
    installed = [
        Path(prefix) / "share" / package / "msg"
        for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
        if prefix
    ]
    source = [SOURCE] if package == PACKAGE else []
    for candidate in (installed + source) if installed_first else (source + installed):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(
        f"no {package} message definitions: neither msgs_schema/msg nor "
        f"share/{package}/msg under AMENT_PREFIX_PATH"
    )


def load(type_name: str, installed_first: bool = False) -> tuple[Field, ...]:
    """The fields of ``package/Name`` read from its .msg file (see ``message_folder``)."""
    package, name = type_name.split("/")
    path = message_folder(package, installed_first) / f"{name}.msg"
    return parse(path.read_text(), package, str(path))
