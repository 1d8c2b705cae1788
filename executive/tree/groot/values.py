"""Parameter values as BehaviorTree.CPP port strings, and back.

A tree file's value is YAML; a BT.CPP port is a string. The plain form is what a Groot2 user
expects to read and type: ``3``, ``1.9``, ``true``, ``ws1``, ``c1;c2`` (BT.CPP's vector
convention), ``{goal}`` for a reference to a parameter (BT.CPP's blackboard pointer, our
``$goal``). Whenever the plain form would read back as something else (the string ``"true"``
for a parameter of any type, a mapping, a string that looks like ``{x}``), the value is written
in BT.CPP's ``json:`` form instead, so :func:`decode` of :func:`encode` always gives the value
back: the round trip is lossless by construction, not by luck.

``tp`` is the parameter's type hint from the registry, or None for the untyped values of a
file's ``parameters:`` and an include's ``with:`` (read back as YAML scalars).
"""

from __future__ import annotations

import json
import math
import re
import types
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import yaml

from screwdrive.spec.schema import Converter, Mark

REF = re.compile(r"^\$([A-Za-z_][A-Za-z0-9_]*)$")
POINTER = re.compile(r"^\{([A-Za-z_][A-Za-z0-9_]*)\}$")
JSON = "json:"
_MARK = Mark("<value>", 1, 1)


class BadValue(ValueError):
    """A port string that cannot be read as the parameter's type; the message says what was expected."""


def bare(tp: Any) -> Any:
    """The type without ``Annotated`` ranges."""
    while get_origin(tp) is Annotated:
        tp = get_args(tp)[0]
    return tp


def _plain_scalar(value: Any) -> str | None:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return value
    return None


def _plain(value: Any, tp: Any) -> str | None:
    """The readable form of a literal value, or None when it has none."""
    tp = bare(tp)
    if get_origin(tp) in (Union, types.UnionType) and isinstance(value, list):
        tp = next((bare(a) for a in get_args(tp) if get_origin(bare(a)) in (list, tuple)), tp)
    if get_origin(tp) in (list, tuple) and isinstance(value, list) and value:
        items = [_plain_scalar(v) for v in value]
        if all(i is not None and i and ";" not in i for i in items):
            return ";".join(i for i in items if i is not None)
        return None
    return _plain_scalar(value)


def _same(a: Any, b: Any) -> bool:
    """Equal in meaning for the loader: True is not 1, but 300 is 300.0."""
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return a == b
    return type(a) is type(b) and a == b


def yaml_literal(value: Any) -> Any:
    """A literal string as a tree file must write it: a leading ``$`` doubled, so it is not a reference."""
    return "$" + value if isinstance(value, str) and value.startswith("$") else value


def encode(raw: Any, tp: Any = None) -> str:
    """The port string of ``raw``, a value as the tree file writes it (``$name`` a reference,
    ``$$`` a literal dollar)."""
    if isinstance(raw, str):
        m = REF.match(raw)
        if m:
            return "{" + m.group(1) + "}"
        if raw.startswith("$$"):
            raw = raw[1:]
    plain = _plain(raw, tp)
    if plain is not None:
        try:
            back = decode(plain, tp)
        except BadValue:
            back = None
        if isinstance(back, str) and back.startswith("$$"):
            back = back[1:]
        if back is not None and _means_same(raw, back, tp):
            return plain
    return JSON + json.dumps(raw, ensure_ascii=False, allow_nan=True)


def _means_same(a: Any, b: Any, tp: Any) -> bool:
    """Whether the loader reads ``a`` and ``b`` alike as a ``tp`` (``[1, 3]`` and ``["1", "3"]`` are
    the same list of hole ids)."""
    if _same(a, b):
        return True
    if tp is None:
        return False
    ca, cb = Converter(), Converter()
    va, vb = ca.convert(a, tp, _MARK, "value"), cb.convert(b, tp, _MARK, "value")
    return not ca.problems and not cb.problems and _same(va, vb)


def _scalar(text: str) -> Any:
    """``text`` read as one YAML scalar (3, 1.9, true, null, ws1); anything else stays the string."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    return value if isinstance(value, (str, int, float, bool)) or value is None else text


def decode(text: str, tp: Any = None) -> Any:
    """The tree-file value of port string ``text`` (a reference as ``$name``, a literal string with
    a leading ``$`` doubled); raise :class:`BadValue` when it is not of type ``tp``."""
    m = POINTER.match(text)
    if m:
        return "$" + m.group(1)
    if len(text) >= 3 and text.startswith("{") and text.endswith("}"):  # BT.CPP would read a pointer here
        raise BadValue("expected {name}, a port of this tree (a tree file has no root blackboard: {@key})")
    if text.startswith(JSON):
        try:
            value = json.loads(text[len(JSON):])
        except ValueError as exc:
            raise BadValue(f"invalid JSON after json: ({exc})") from None
        return yaml_literal(value)
    return yaml_literal(_typed(text, bare(tp)))


def _typed(text: str, tp: Any) -> Any:
    if tp is None or tp is Any:
        return _scalar(text)
    origin = get_origin(tp)
    if origin is Literal:
        for choice in get_args(tp):
            if _plain_scalar(choice) == text:
                return choice
        raise BadValue("expected one of " + ", ".join(str(_plain_scalar(c)) for c in get_args(tp)))
    if origin in (Union, types.UnionType):
        arms = [a for a in get_args(tp) if a is not type(None)]
        for arm in arms:
            try:
                return _typed(text, bare(arm))
            except BadValue:
                continue
        raise BadValue("expected " + " or ".join(_what(bare(a)) for a in arms))
    if origin in (list, tuple):
        args = [a for a in get_args(tp) if a is not Ellipsis]
        item = bare(args[0]) if len(args) == 1 else None
        return [_typed(part, item) for part in text.split(";")] if text else []
    if tp is bool:
        if text.lower() in ("true", "false"):
            return text.lower() == "true"
        raise BadValue("expected true or false")
    if tp is int:
        if re.fullmatch(r"[+-]?[0-9]+", text.strip()):
            return int(text)
        raise BadValue("expected an integer")
    if tp is float:
        if re.fullmatch(r"[+-]?[0-9]+", text.strip()):
            return int(text)
        try:
            number = float(text)
        except ValueError:
            raise BadValue("expected a number") from None
        if not math.isfinite(number):
            raise BadValue("expected a finite number")
        return number
    if tp is str:
        return text
    raise BadValue(f"expected json: (a {_what(tp)} has no plain form)")


def _what(tp: Any) -> str:
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(tp, "value")


def cpp_type(tp: Any) -> str:
    """The type BT.CPP's TreeNodesModel shows for a port (``std::string`` for a choice of words)."""
    tp = bare(tp)
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        arms = [a for a in get_args(tp) if a is not type(None)]
        return cpp_type(arms[0]) if len(arms) == 1 else "BT::Any"
    if origin in (list, tuple):
        args = [a for a in get_args(tp) if a is not Ellipsis]
        return f"std::vector<{cpp_type(args[0])}>" if len(args) == 1 else "BT::Any"
    if origin is Literal:
        return "std::string"
    return {bool: "bool", int: "int", float: "double", str: "std::string"}.get(tp, "BT::Any")


def cpp_type_of_value(value: Any) -> str | None:
    """The port type of an untyped parameter, from its default (None when it has none)."""
    if value is None:
        return None
    return cpp_type(type(value)) if isinstance(value, (bool, int, float, str)) else "BT::Any"
