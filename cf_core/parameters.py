"""Declared, validated parameters for scenarios and models.

A parameter set is a frozen dataclass whose fields carry a ``Spec`` (help text, range,
choices) in their metadata. ``from_values`` builds one from user overrides with one-line
errors; the ROS nodes turn the same specs into parameter descriptors.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")


class ParameterError(ValueError):
    """A parameter is unknown, has the wrong type or is out of range (message is one line)."""


@dataclass(frozen=True)
class Spec:
    """What a parameter means and which values it admits; where it is a command-line option
    (``cf_harness.config_cli``), how that is spelled."""

    help: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    flag: str | None = None  # the option's flag (default ``--field-name``)
    metavar: str | None = None  # the option's value in the help (default the flag's upper case)


def parameter(
    default: Any,
    help: str,  # noqa: A002 (argparse's and ROS's word)
    minimum: float | None = None,
    maximum: float | None = None,
    choices: tuple[str, ...] | None = None,
    read_only: bool = False,
    flag: str | None = None,
    metavar: str | None = None,
) -> Any:
    """A dataclass field carrying its ``Spec``: the one way this project declares a setting
    with help, whether it becomes a ROS parameter (a model's, a scenario's) or a script's
    option (``cf_harness.config_cli.add_options``). A dict or list default is copied per
    instance."""
    spec = Spec(help, minimum, maximum, choices, read_only, flag, metavar)
    if isinstance(default, (dict, list)):
        return field(default_factory=lambda: type(default)(default), metadata={"spec": spec})
    return field(default=default, metadata={"spec": spec})


def specs(cls: type) -> dict[str, tuple[type, Any, Spec]]:
    """Name -> (type, default, spec) for every declared parameter of ``cls``."""
    out: dict[str, tuple[type, Any, Spec]] = {}
    hints = {f.name: f for f in dataclasses.fields(cls)}
    for name, f in hints.items():
        if "spec" not in f.metadata:
            continue
        out[name] = (type(f.default), f.default, f.metadata["spec"])
    return out


def parse_text(text: str, kind: type) -> Any:
    """Convert command-line text to ``kind`` (bool, int, float or str); raise ParameterError."""
    if kind is bool:
        lowered = text.strip().lower()
        if lowered in ("true", "1", "yes", "on"):
            return True
        if lowered in ("false", "0", "no", "off"):
            return False
        raise ParameterError(f"expected true or false, got {text!r}")
    if kind is int:
        try:
            return int(text)
        except ValueError:
            raise ParameterError(f"expected an integer, got {text!r}") from None
    if kind is float:
        try:
            return float(text)
        except ValueError:
            raise ParameterError(f"expected a number, got {text!r}") from None
    return text


def coerce(name: str, value: Any, kind: type, spec: Spec) -> Any:
    """Check one value against its type and spec; return it in the declared type."""
    if isinstance(value, str) and kind is not str:
        try:
            value = parse_text(value, kind)
        except ParameterError as error:
            raise ParameterError(f"parameter '{name}': {error}") from None
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if kind is bool and not isinstance(value, bool):
        raise ParameterError(f"parameter '{name}': expected true or false, got {value!r}")
    if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise ParameterError(f"parameter '{name}': expected an integer, got {value!r}")
    if kind is float and not isinstance(value, float):
        raise ParameterError(f"parameter '{name}': expected a number, got {value!r}")
    if kind is str and not isinstance(value, str):
        raise ParameterError(f"parameter '{name}': expected a string, got {value!r}")
    if kind in (int, float):
        if not math.isfinite(value):
            raise ParameterError(f"parameter '{name}': must be finite, got {value!r}")
        if spec.minimum is not None and value < spec.minimum:
            raise ParameterError(f"parameter '{name}': {value} is below the minimum {spec.minimum}")
        if spec.maximum is not None and value > spec.maximum:
            raise ParameterError(f"parameter '{name}': {value} is above the maximum {spec.maximum}")
    if spec.choices is not None and value not in spec.choices:
        raise ParameterError(
            f"parameter '{name}': {value!r} is not one of {', '.join(spec.choices)}"
        )
    return value


def from_values(cls: type[T], values: Mapping[str, Any], base: T | None = None) -> T:
    """Build ``cls`` from ``base`` (or defaults) with ``values`` applied and checked."""
    declared = specs(cls)
    for name in values:
        if name not in declared:
            raise ParameterError(
                f"unknown parameter '{name}' (known: {', '.join(sorted(declared))})"
            )
    changes = {
        name: coerce(name, value, declared[name][0], declared[name][2])
        for name, value in values.items()
    }
    instance = dataclasses.replace(base, **changes) if base is not None else cls(**changes)
    check = getattr(instance, "validate", None)
    if check is not None:
        check()
    return instance


def as_dict(instance: Any) -> dict[str, Any]:
    """Declared parameters of ``instance`` as a plain dict (for summaries and YAML)."""
    return {name: getattr(instance, name) for name in specs(type(instance))}
