"""Command-line options generated from config dataclasses, so a script never re-declares them.

Rule: a field declared with ``cf_core.parameters.parameter`` (a ``Spec`` in its metadata) is
an option, spelled ``--field-name`` (or the spec's ``flag``; its ``metavar`` and ``choices``
too, and its ``minimum`` and ``maximum`` checked), with the field's default and a type read
from its annotation: int, float, str; bool is a switch (``store_true``); ``X | None`` an
option whose default None means "not given" (``bool | None``: ``--flag``/``--no-flag``);
``tuple[int, ...]`` a comma list (``128,128``); ``list[str]`` a repeatable option; ``dict`` a
repeated ``NAME:=VALUE``. A ``flag`` without dashes is a positional (a ``list[str]`` one
takes one or more values). A field holding a
dataclass adds that dataclass's options (``dest`` ``learner.actor_lr``). ``overrides`` (by
dotted field name) change the argparse keywords where the command line differs from the
config: a registry's choices, a required option, a default the script computes from other
options. ``from_options`` builds the config back from the parsed namespace; fields that are
not options keep their defaults.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, TypeVar

from cf_core.parameters import ParameterError, Spec, coerce
from cf_harness.run_options import OneLineParser, parse_assignments

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")


def _checked(kind: type, spec: Spec, flag: str) -> Callable[[str], Any]:
    """argparse's type for a ranged number: the text as ``kind``, within the spec's range."""

    def convert(text: str) -> Any:
        try:
            return coerce(flag, text, kind, spec)
        except ParameterError as error:  # argparse names the option itself
            reason = str(error).removeprefix(f"parameter '{flag}': ")
            raise argparse.ArgumentTypeError(reason) from None

    return convert


def _int_list(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got '{text}'"
        ) from None


def _assignment(text: str) -> tuple[str, str]:
    try:
        ((name, value),) = parse_assignments([text]).items()
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return name, value


def _optional(kind: Any) -> Any:
    """``X`` of an annotation ``X | None`` (an option whose default None means "not given");
    None for any other annotation."""
    arguments = typing.get_args(kind)
    if typing.get_origin(kind) in (typing.Union, types.UnionType) and type(None) in arguments:
        (base,) = (a for a in arguments if a is not type(None))
        return base
    return None


def _keywords(kind: Any, default: Any) -> dict[str, Any]:
    """argparse keywords for a field annotated ``kind`` whose default is ``default``."""
    base = _optional(kind)
    if base is bool:  # --flag / --no-flag, None when neither is given
        return {"action": argparse.BooleanOptionalAction, "default": default}
    if base is not None:
        return {"type": base, "default": default}
    if kind is bool:
        return {"action": "store_true", "default": default}
    if typing.get_origin(kind) is tuple:
        return {"type": _int_list, "default": default}
    if kind is dict or typing.get_origin(kind) is dict:
        return {"type": _assignment, "action": "append", "default": [], "metavar": "NAME:=VALUE"}
    if typing.get_origin(kind) is list:  # repeatable: every occurrence, in order
        return {"type": typing.get_args(kind)[0], "action": "append", "default": []}
    return {"type": kind, "default": default}


def _positional(keywords: dict[str, Any], kind: Any) -> dict[str, Any]:
    """A positional's keywords: its flag is its name (the field's), a list takes one or
    more values, and argparse's own name for it shows in the help."""
    kept = {k: v for k, v in keywords.items() if k in ("type", "help", "choices")}
    if typing.get_origin(kind) is list:
        kept["nargs"] = "+"
    return kept


def _default(field: dataclasses.Field) -> Any:
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return field.default


def add_options(
    parser: argparse.ArgumentParser,
    cls: type,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    prefix: str = "",
) -> None:
    """Add an option to ``parser`` for every documented field of ``cls`` (and nested ones)."""
    overrides = overrides or {}
    hints = typing.get_type_hints(cls)
    for field in dataclasses.fields(cls):
        dest, kind = prefix + field.name, hints[field.name]
        if isinstance(kind, type) and dataclasses.is_dataclass(kind):
            add_options(parser, kind, overrides, prefix=f"{dest}.")
            continue
        spec = field.metadata.get("spec")
        if spec is None:
            continue
        flag = spec.flag or "--" + field.name.replace("_", "-")
        # argparse formats help with %: a literal one ("0.5 %") is escaped
        keywords = {
            **_keywords(kind, _default(field)),
            "dest": dest,
            "help": spec.help.replace("%", "%%"),
        }
        base = _optional(kind) or kind  # the value's type, given or not
        if base in (int, float) and (spec.minimum is not None or spec.maximum is not None):
            keywords["type"] = _checked(base, spec, flag)
        if spec.choices is not None:
            keywords["choices"] = spec.choices
        override = overrides.get(dest, {})
        if spec.metavar is not None:
            keywords["metavar"] = spec.metavar
        elif base is not bool and override.get("choices", spec.choices) is None:
            # the flag's name, not the dest's; an option with choices shows them instead
            keywords.setdefault("metavar", flag.lstrip("-").replace("-", "_").upper())
        if not flag.startswith("-"):  # a positional: argparse names it by its dest
            keywords = _positional(keywords, kind)
        keywords.update(override)
        parser.add_argument(flag, **keywords)


def from_options(cls: type[T], namespace: argparse.Namespace, prefix: str = "", **values: Any) -> T:
    """An instance of ``cls`` from the options ``add_options`` added; ``values`` win."""
    hints, options = typing.get_type_hints(cls), vars(namespace)
    for field in dataclasses.fields(cls):
        dest, kind = prefix + field.name, hints[field.name]
        if field.name in values or not field.init:
            continue
        if isinstance(kind, type) and dataclasses.is_dataclass(kind):
            values[field.name] = from_options(kind, namespace, prefix=f"{dest}.")
        elif dest in options:
            value = options[dest]
            if kind is dict or typing.get_origin(kind) is dict:
                value = dict(value)  # the NAME:=VALUE pairs
            elif typing.get_origin(kind) is list:
                value = list(value)
            values[field.name] = value
    return cls(**values)


def options_parser(prog: str, description: str | None) -> OneLineParser:
    """An empty parser for a script: errors one line and exit 2, ``description`` as written
    (``add_options`` then adds its options)."""
    return OneLineParser(
        prog=prog, description=description, formatter_class=argparse.RawDescriptionHelpFormatter
    )


def parse_options(
    cls: type[T],
    argv: list[str] | None,
    prog: str,
    description: str | None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> T:
    """A script's whole command line: ``cls``'s options, parsed from ``argv`` (None: the
    process's), errors one line and exit 2, help text ``description`` as written."""
    parser = options_parser(prog, description)
    add_options(parser, cls, overrides)
    return from_options(cls, parser.parse_args(argv))
