"""Parsing of run options shared by the scripts: ``-p name:=value`` and params YAML files."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

import yaml

from cf_core.parameters import ParameterError

ROS_PARAMETERS_KEY = "ros__parameters"
SHARED_SECTION = "/**"
NODE_ONLY_KEYS = {"vehicle_id", "use_sim_time"}


def refuse(prog: str, message: str) -> NoReturn:
    """A command line refused: one line on stderr, exit 2."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    sys.exit(2)


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line and exit 2."""

    def error(self, message: str) -> NoReturn:
        refuse(self.prog, message)


def parse_assignments(items: list[str]) -> dict[str, str]:
    """``["steps:=100", "idm.max_accel:=2"]`` -> ``{"steps": "100", ...}`` (values as text)."""
    values: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition(":=")
        if not sep or not name.strip():
            raise ParameterError(f"malformed parameter '{item}' (expected name:=value)")
        values[name.strip()] = value.strip()
    return values


def parse_controller_assignment(text: str) -> str | dict[str, str]:
    """``idm`` for every vehicle, or ``av_0=bcm,av_1=idm`` per vehicle."""
    if "=" not in text:
        return text.strip()
    mapping = {}
    for part in text.split(","):
        vehicle, sep, model = part.partition("=")
        if not sep or not vehicle.strip() or not model.strip():
            raise ParameterError(
                f"malformed controller mapping entry '{part}' (expected VEHICLE=MODEL)"
            )
        mapping[vehicle.strip()] = model.strip()
    return mapping


def vehicle_assignment(
    mapping: Mapping[str, str], ids: Sequence[str], where: str
) -> dict[str, str]:
    """Each of ``ids``' model under a per-vehicle ``mapping`` (the vehicles it leaves out:
    SUMO's driver); ParameterError names a vehicle of ``mapping`` not in ``ids`` (``where``
    says where they are)."""
    unknown = sorted(set(mapping) - set(ids))
    if unknown:
        raise ParameterError(
            f"no controllable vehicle {', '.join(unknown)} in {where} (have {', '.join(ids)})"
        )
    return {vehicle: mapping.get(vehicle, "sumo") for vehicle in ids}


def _flatten(prefix: str, mapping: dict, out: dict[str, Any]) -> None:
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            _flatten(f"{name}.", value, out)
        else:
            out[name] = value


def load_params_file(path: str | Path) -> dict[str, Any]:
    """Read a flat ``name: value`` YAML or a ROS 2 params file.

    From a ROS 2 params file the ``/**`` section is taken: the scenario and controller
    parameters every node shares (node sections configure the nodes themselves). Nested
    mappings become dotted names (``idm: {max_accel: 2.0}`` -> ``idm.max_accel``).
    """
    try:
        text = Path(path).read_text()
    except OSError as error:
        raise ParameterError(f"cannot read params file {path}: {error.strerror}") from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ParameterError(f"params file {path} is not valid YAML{where}") from None
    if document is None:
        return {}
    if not isinstance(document, dict):
        raise ParameterError(f"params file {path} must hold a mapping of names to values")
    values: dict[str, Any] = {}
    is_ros = any(
        isinstance(node, dict) and ROS_PARAMETERS_KEY in node for node in document.values()
    )
    ros_sections = [
        node[ROS_PARAMETERS_KEY]
        for name, node in document.items()
        if name == SHARED_SECTION and isinstance(node, dict) and ROS_PARAMETERS_KEY in node
    ]
    if is_ros:
        for section in ros_sections:
            if not isinstance(section, dict):
                raise ParameterError(f"params file {path}: {ROS_PARAMETERS_KEY} must be a mapping")
            _flatten("", section, values)
        for key in NODE_ONLY_KEYS:
            values.pop(key, None)
    else:
        _flatten("", document, values)
    return values
