"""Command-line options generated from an options dataclass: one flag per field, its default and help from the class.

``add_option_arguments(parser, TrackingOptions)`` declares ``--max-iterations``,
``--tolerance``, ``--color/--no-color``, ..., and the fields of its nested
options (``--inward-rays/--no-inward-rays``, ``--rigid-head/--no-rigid-head``,
...), each in an argument group named after its class. The flag is the field's
name with dashes, the default is the field's value in the class's defaults
(so a nested field shows the default its holder gives it), the help is the
first sentence of the field's entry in the class's numpydoc ``Parameters``,
and a value is checked by the class itself (its ``__post_init__`` message is
the usage error). :func:`options_from_arguments` builds the options back from
the parsed arguments.

Supported field types: ``bool`` (``--x/--no-x``), ``int``, ``float`` (``inf``
accepted where the class accepts it) and ``str`` with ``metadata={"choices": ...}``.
"""
from __future__ import annotations

import argparse
import dataclasses
import re
import typing

from meshlab_filters.errors import FilterParameterError

__all__ = ["add_option_arguments", "options_from_arguments", "option_flag", "field_help"]


def option_flag(name: str) -> str:
    """``max_iterations`` -> ``--max-iterations``."""
    return "--" + name.replace("_", "-")


def field_help(cls) -> dict:
    """``field -> first sentence`` of each entry of the ``Parameters`` of ``cls``'s docstring (markup removed)."""
    doc = cls.__doc__ or ""
    m = re.search(r"\n\s*Parameters\n\s*-+\n(.*?)(\n\s*\n\s*[A-Z][a-z]+\n\s*-+\n|\Z)", doc, re.S)
    if not m:
        return {}
    out, name, lines = {}, None, []
    for line in m.group(1).splitlines():
        head = re.match(r"^\s{4}(\w+)\s*:", line)
        if head and not line.startswith(" " * 8):
            if name:
                out[name] = _first_sentence(" ".join(lines))
            name, lines = head.group(1), []
        elif name:
            lines.append(line.strip())
    if name:
        out[name] = _first_sentence(" ".join(lines))
    return out


def _first_sentence(text: str) -> str:
    text = re.sub(r":\w+:`~?([\w.]+\.)?([\w]+)`", r"\2", text)     # :func:`~a.b.c` -> c
    text = text.replace("``", "").replace("%", "%%")
    depth = 0
    for i, ch in enumerate(text):             # the first full stop outside parentheses
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if ch == "." and depth <= 0 and (i + 1 == len(text) or text[i + 1] == " "):
            return text[:i].strip()
    return text.strip()


def _leaves(options_cls):
    """``(holder class, field, default value)`` of every non-nested field, nested options flattened."""
    default = options_cls()

    def walk(obj):
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value) and not isinstance(value, type):
                yield from walk(value)
            else:
                yield type(obj), f, value
    return list(walk(default))


def _parser_of(cls, f):
    hint = typing.get_type_hints(cls)[f.name]
    if hint is bool:
        return None
    if hint not in (int, float, str):
        raise TypeError(f"{cls.__name__}.{f.name}: no command-line form for a field of type {hint!r}; "
                        f"skip it or give it a hand-written option")
    convert = {int: int, float: float, str: str}[hint]

    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {hint.__name__ if hint is not float else 'a number'}, "
                                             f"got {text!r}") from None
        try:
            cls(**{f.name: value})           # the class's own check of this one field
        except FilterParameterError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return value
    parse.kind = hint
    return parse


def add_option_arguments(parser: argparse.ArgumentParser, options_cls, *, skip=(), aliases: dict | None = None) -> list:
    """Declare one option per field of ``options_cls`` (nested options flattened); return the dests.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    options_cls : subclass of :class:`meshlab_filters.options.Options`
    skip : iterable of str
        Fields left out (declared by hand, or not for the command line).
    aliases : dict of str to sequence of str, optional
        Other spellings of a field's flag, hidden from the help (``{"max_iterations": ["--iterations"]}``).
    """
    aliases = aliases or {}
    groups: dict = {}
    docs: dict = {}
    dests = []
    for holder, f, default in _leaves(options_cls):
        if f.name in skip:
            continue
        if holder not in groups:
            groups[holder] = parser.add_argument_group(f"{_words(holder.__name__)} ({holder.__name__})")
            docs[holder] = field_help(holder)
        group = groups[holder]
        text = docs[holder].get(f.name, f.name.replace("_", " "))
        parse = _parser_of(holder, f)
        flag = option_flag(f.name)
        if parse is None:
            group.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction, default=default,
                               help=f"{text} (default: {'on' if default else 'off'})")
        else:
            choices = f.metadata.get("choices")
            group.add_argument(flag, dest=f.name, type=parse, default=default, choices=choices,
                               metavar=None if choices else ("N" if parse.kind is int else "X"),
                               help=f"{text} (default: %(default)s)")
        for alias in aliases.get(f.name, ()):
            if parse is None:
                group.add_argument(alias, dest=f.name, action=argparse.BooleanOptionalAction,
                                   default=argparse.SUPPRESS, help=argparse.SUPPRESS)
            else:
                group.add_argument(alias, dest=f.name, type=parse, default=argparse.SUPPRESS, help=argparse.SUPPRESS)
        dests.append(f.name)
    return dests


def _words(name: str) -> str:
    """``TrackingOptions`` -> ``tracking options``."""
    return re.sub(r"(?<!^)([A-Z])", r" \1", name).lower()


def options_from_arguments(args: argparse.Namespace, options_cls, base=None):
    """The ``options_cls`` the parsed ``args`` give (the fields of :func:`add_option_arguments`; others ignored)."""
    given = {holder_field.name: getattr(args, holder_field.name)
             for _, holder_field, _ in _leaves(options_cls) if hasattr(args, holder_field.name)}
    return options_cls.from_keywords(base, **given)
