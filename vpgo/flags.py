"""Command-line flags generated from a config dataclass: the dataclass owns every default.

Field ``some_name`` becomes ``--some-name`` with the field's type and default; a bool
field becomes ``--some-name/--no-some-name``; ``tuple[str, ...]`` takes one or more
values. The CLI gives help texts and choices by field name, and any name it gives that
is not a field is an error, so a flag cannot silently miss its setting. A parser made with
``formatter_class=DefaultsHelp`` shows the defaults in ``--help``.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing


class DefaultsHelp(argparse.HelpFormatter):
    """Help that ends with the default, unless it is None or the help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.default not in (None, argparse.SUPPRESS) and "default" not in text and action.option_strings:
            text += " (default: %(default)s)"
        return text


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def add_config_flags(parser: argparse.ArgumentParser | argparse._ArgumentGroup, config_class,
                     help: dict[str, str], choices: dict[str, tuple] | None = None,
                     skip: tuple[str, ...] = ()) -> None:
    """A flag for every field of ``config_class`` except ``skip``. Fields without a default
    are required."""
    choices = choices or {}
    names = {f.name for f in dataclasses.fields(config_class)}
    unknown = (set(help) | set(choices) | set(skip)) - names
    if unknown:
        raise TypeError(f"{config_class.__name__} has no fields {sorted(unknown)}")
    hints = typing.get_type_hints(config_class)
    for field in dataclasses.fields(config_class):
        if field.name in skip:
            continue
        kind = hints[field.name]
        options: dict = {"help": help.get(field.name), "dest": field.name}
        if field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            options["required"] = True
        else:
            options["default"] = field.default if field.default is not dataclasses.MISSING else field.default_factory()
        if kind is bool:
            options["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(kind) is tuple:
            options.update(nargs="+", type=typing.get_args(kind)[0])
        else:
            if isinstance(kind, types.UnionType):  # X | None
                kind = next(a for a in typing.get_args(kind) if a is not type(None))
            options["type"] = kind
        if field.name in choices:
            options["choices"] = choices[field.name]
        parser.add_argument(_flag(field.name), **options)


def config_from_args(config_class, args: argparse.Namespace, **values):
    """``config_class`` from the parsed flags of its fields (tuples as tuples), and ``values``."""
    parsed = {f.name: getattr(args, f.name) for f in dataclasses.fields(config_class)
              if f.name not in values and hasattr(args, f.name)}
    parsed = {k: tuple(v) if isinstance(v, list) else v for k, v in parsed.items()}
    return config_class(**parsed, **values)
