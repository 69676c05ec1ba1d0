"""Config dataclasses as the one source of every setting.

The type, doc line and default of each field of a stage's config dataclass give the type check of
a config file's section (`config.section_from_dict`), the pipeline's JSON schema
(`corpus_tools.core.schema`) and the stage's setting options on the command line
(`corpus_tools.cli`). A field's doc line is the `#:` comment above it (Sphinx's convention);
a subclass that declares a field again with another default keeps its base's doc line.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import inspect
import json
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, Union

_FIELD = re.compile(r"(\w+)\s*:")
_NUMBER_TEXT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")
_PLURALS = {bool: "booleans", int: "integers", float: "numbers", str: "strings"}
_SCALARS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


@dataclass(frozen=True)
class Setting:
    """One field of a config dataclass: name, resolved type, default value and doc line."""

    name: str
    hint: Any
    default: Any
    doc: str


@functools.cache
def settings_of(cls: type) -> tuple[Setting, ...]:
    """The fields of config dataclass `cls` in declaration order."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    out = []
    for f in dataclasses.fields(cls):
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        out.append(Setting(f.name, hints[f.name], default, docs.get(f.name, "")))
    return tuple(out)


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> its `#:` doc line, from `cls` and its bases (the nearest declaration wins)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if dataclasses.is_dataclass(klass) and klass is not object:
            docs.update(_own_docs(klass))
    return docs


def _own_docs(cls: type) -> dict[str, str]:
    try:
        lines = inspect.getsource(cls).splitlines()
    except (OSError, TypeError):
        return {}
    start = next(i for i, line in enumerate(lines) if line.lstrip().startswith("class "))
    body = [line for line in lines[start + 1:] if line.strip()]
    indent = len(body[0]) - len(body[0].lstrip()) if body else 0
    docs: dict[str, str] = {}
    pending: list[str] = []
    for line in body:
        text = line.strip()
        at_body_level = len(line) - len(line.lstrip()) == indent
        if text.startswith("#:"):
            pending.append(text[2:].strip())
            continue
        match = _FIELD.match(text) if at_body_level else None
        if match and pending:
            docs[match.group(1)] = " ".join(pending)
        if at_body_level or not text.startswith("#"):
            pending = []
    return docs


# --------------------------------------------------------------------------- types

def _arms(hint: Any) -> tuple[Any, ...] | None:
    """The non-None members of an `X | None` hint, or None if `hint` is no union."""
    if typing.get_origin(hint) in (Union, types.UnionType):
        return tuple(a for a in typing.get_args(hint) if a is not type(None))
    return None


def optional(hint: Any) -> bool:
    return typing.get_origin(hint) in (Union, types.UnionType) and type(None) in typing.get_args(hint)


def describe(hint: Any) -> str:
    """What a value of `hint` must be, in words ("an integer", "one of "mse", "huber"")."""
    arms, origin, args = _arms(hint), typing.get_origin(hint), typing.get_args(hint)
    if arms is not None:
        return " or ".join(describe(a) for a in arms) + (" or null" if optional(hint) else "")
    if hint in _SCALARS:
        return _SCALARS[hint]
    if origin is Literal:
        return "one of " + ", ".join(json.dumps(a) for a in args)
    if origin is tuple:
        items = args[:1] if len(args) == 2 and args[1] is Ellipsis else args
        kinds = set(items)
        count = "" if items is not args else f"{len(args)} "
        return f"a list of {count}{_PLURALS.get(kinds.pop(), 'values') if len(kinds) == 1 else 'values'}"
    if origin is dict or dataclasses.is_dataclass(hint):
        return "a mapping"
    return "a value"


def did_you_mean(unknown: list[str], known: typing.Iterable[str]) -> str:
    """` (did you mean 'x' -> 'y'?)`: the nearest valid name of each misspelt key, or ""."""
    known = sorted(known)
    near = {key: difflib.get_close_matches(str(key), known, n=1) for key in unknown}
    hints = [f"{key!r} -> {match[0]!r}" for key, match in near.items() if match]
    return f" (did you mean {', '.join(hints)}?)" if hints else ""


def shown(value: Any) -> str:
    """`value` as a config file spells it (JSON), cut to 60 characters."""
    text = json.dumps(value, default=str)
    return text if len(text) <= 60 else text[:57] + "..."


def mismatch(hint: Any, value: Any) -> str:
    """The one-line reason why `value` is not a `hint`: the expected type and the value given."""
    return wrong_type(describe(hint), value, float in (_arms(hint) or (hint,)))


def wrong_type(expected: str, value: Any, number: bool) -> str:
    """"expected <expected>, got <value>" (the wording of every type error of a config), with a hint
    where a number was expected and YAML read one as text."""
    reason = f"expected {expected}, got {shown(value)}"
    if number and isinstance(value, str) and _NUMBER_TEXT.fullmatch(value) and "." not in value:
        spelled_out = re.sub(r"(\d)([eE])", r"\1.0\2", value, count=1)
        reason += f" (YAML reads exponent notation without a decimal point as text: write {spelled_out})"
    return reason


def checked(hint: Any, value: Any) -> Any:
    """`value` if it is a `hint` (lists become tuples, mappings dicts), else TypeError.

    A mapping for a dataclass is returned as it is (the caller builds the nested section);
    hints this module does not know accept anything."""
    arms, origin, args = _arms(hint), typing.get_origin(hint), typing.get_args(hint)
    if arms is not None:
        if value is None and optional(hint):
            return None
        for arm in arms:
            try:
                return checked(arm, value)
            except TypeError:
                pass
        raise TypeError(hint)
    if hint in _SCALARS:
        ok = {bool: lambda v: isinstance(v, bool), int: lambda v: isinstance(v, int) and not isinstance(v, bool),
              float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
              str: lambda v: isinstance(v, str)}[hint](value)
    elif origin is Literal:
        ok = any(value == a and type(value) is type(a) for a in args)
    elif origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise TypeError(hint)
        items = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else list(args)
        if len(items) != len(value):
            raise TypeError(hint)
        return tuple(checked(h, v) for h, v in zip(items, value, strict=True))
    elif origin is dict:
        if not isinstance(value, Mapping):
            raise TypeError(hint)
        return {checked(args[0], k): checked(args[1], v) for k, v in value.items()}
    elif dataclasses.is_dataclass(hint):
        ok = isinstance(value, (Mapping, hint))
    else:
        ok = True
    if not ok:
        raise TypeError(hint)
    return value


# --------------------------------------------------------------------------- command line

def on_command_line(hint: Any) -> bool:
    """Whether a field of this type is a command-line option: scalars, optional scalars and lists of them."""
    arms, origin, args = _arms(hint), typing.get_origin(hint), typing.get_args(hint)
    if arms is not None:
        return len(arms) == 1 and on_command_line(arms[0]) and typing.get_origin(arms[0]) is not tuple
    if origin is tuple:
        return all(a in _SCALARS and a is not bool for a in args if a is not Ellipsis)
    return hint in _SCALARS or origin is Literal


def from_text(hint: Any, text: str) -> Any:
    """A command-line word as a value of scalar `hint` ("none" for an optional one's null); ValueError
    with the expected type otherwise."""
    arms = _arms(hint)
    if arms is not None:
        return None if optional(hint) and text.lower() in ("none", "null") else from_text(arms[0], text)
    try:
        if hint is int:
            return int(text)
        if hint is float:
            return float(text)
    except ValueError:
        raise ValueError(mismatch(hint, text)) from None
    if typing.get_origin(hint) is Literal and text not in typing.get_args(hint):
        raise ValueError(mismatch(hint, text))
    return text


def item_hint(hint: Any) -> Any:
    """The element type of a list setting (tuple[int, ...] -> int), else `hint` itself."""
    return typing.get_args(hint)[0] if typing.get_origin(hint) is tuple else hint


def metavar(hint: Any) -> str:
    """How a setting's help names its value: N (integer), X (number), TEXT, or the choices."""
    hint = item_hint(hint)
    arms = _arms(hint)
    hint = arms[0] if arms else hint
    if typing.get_origin(hint) is Literal:
        return "{" + ",".join(typing.get_args(hint)) + "}"
    return {int: "N", float: "X"}.get(hint, "TEXT")


def list_length(hint: Any) -> int | str | None:
    """argparse's nargs for a list setting: "+" for any length, n for a fixed one, None for a scalar."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) is not tuple:
        return None
    return "+" if len(args) == 2 and args[1] is Ellipsis else len(args)


def spelled(value: Any) -> str:
    """A default as the command line spells it: `64 64` for a list, `none` for null."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return " ".join(spelled(v) for v in value)
    return str(value)


# --------------------------------------------------------------------------- JSON schema

def json_schema(hint: Any) -> dict[str, Any]:
    """The JSON schema of a value of `hint` (a dataclass: `section_schema`)."""
    arms, origin, args = _arms(hint), typing.get_origin(hint), typing.get_args(hint)
    if arms is not None:
        parts = [json_schema(a) for a in arms] + ([{"type": "null"}] if optional(hint) else [])
        if all(set(p) == {"type"} for p in parts):
            return {"type": [p["type"] for p in parts]}
        return {"anyOf": parts}
    if hint in _SCALARS:
        return {"type": {bool: "boolean", int: "integer", float: "number", str: "string"}[hint]}
    if origin is Literal:
        return {"enum": list(args)}
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": json_schema(args[0])}
        return {"type": "array", "prefixItems": [json_schema(a) for a in args], "minItems": len(args),
                "maxItems": len(args)}
    if origin is dict:
        return {"type": "object", "additionalProperties": json_schema(args[1])}
    if dataclasses.is_dataclass(hint):
        return section_schema(hint)
    return {}


def or_null(schema: dict[str, Any]) -> dict[str, Any]:
    """`schema` that also accepts null (a section key set to null keeps the default)."""
    kind = schema.get("type")
    if isinstance(kind, str):
        return {**schema, "type": [kind, "null"]}
    if isinstance(kind, list):
        return schema if "null" in kind else {**schema, "type": [*kind, "null"]}
    if set(schema) == {"enum"}:
        return schema if None in schema["enum"] else {"enum": [*schema["enum"], None]}
    return {"anyOf": [schema, {"type": "null"}]}


def section_schema(cls: type) -> dict[str, Any]:
    """The JSON schema of one config section: an object of exactly `cls`'s fields, typed and described;
    every field may also be null: None for an optional field, else its default (`config.section_from_dict`)."""
    properties = {}
    for s in settings_of(cls):
        properties[s.name] = {**or_null(json_schema(s.hint)), **({"description": s.doc} if s.doc else {})}
    doc = inspect.getdoc(cls) or ""
    summary = "" if doc.startswith(f"{cls.__name__}(") else doc.split("\n\n")[0].replace("\n", " ")
    return {"type": "object", **({"description": summary} if summary else {}), "additionalProperties": False,
            "properties": properties}
