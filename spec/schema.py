"""Located YAML and typed-schema checking, for every file a user writes.

Tree, part, cell, scenario and noise-profile files are all YAML written by hand, so every error
has to point at ``path:line:col``. This module reads YAML into plain ``dict``/``list`` subclasses
that remember where each key and value stood, and converts mappings into dataclasses from their
type hints, collecting *all* problems of a file instead of stopping at the first.

It is the bottom floor (``screwdrive.spec``): the part model, cells, scenarios and trees all read
their files through it, and it knows nothing about trees, devices or behaviours.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import yaml

from screwdrive.spec.errors import UserError


@dataclass(frozen=True)
class Mark:
    """A place in a source file; line and column are 1-based, as editors show them."""

    path: str
    line: int
    col: int

    def __str__(self) -> str:
        return f"{self.path}:{self.line}:{self.col}"


@dataclass(frozen=True)
class Problem:
    """One error in a user's file."""

    mark: Mark
    message: str

    def __str__(self) -> str:
        return f"{self.mark}: {self.message}"


class SpecError(UserError):
    """One or more problems in user-written files; ``str()`` lists them one per line."""

    def __init__(self, problems: Iterable[Problem]):
        self.problems = sorted(set(problems), key=lambda p: (p.mark.path, p.mark.line, p.mark.col, p.message))
        super().__init__("\n".join(str(p) for p in self.problems))


class LDict(dict):
    """A mapping that remembers where it, each key and each value stood."""

    mark: Mark
    key_marks: dict[Any, Mark]
    value_marks: dict[Any, Mark]

    def key_mark(self, key: Any) -> Mark:
        return self.key_marks.get(key, self.mark)

    def value_mark(self, key: Any) -> Mark:
        return self.value_marks.get(key, self.mark)


class LList(list):
    """A sequence that remembers where it and each item stood."""

    mark: Mark
    item_marks: list[Mark]

    def item_mark(self, i: int) -> Mark:
        return self.item_marks[i] if 0 <= i < len(self.item_marks) else self.mark


def mark_of(node: yaml.Node, path: str) -> Mark:
    return Mark(path, node.start_mark.line + 1, node.start_mark.column + 1)


def _construct(node: yaml.Node, path: str, problems: list[Problem], scalars: yaml.SafeLoader) -> Any:
    if isinstance(node, yaml.MappingNode):
        out = LDict()
        out.mark, out.key_marks, out.value_marks = mark_of(node, path), {}, {}
        for key_node, value_node in node.value:
            key = _construct(key_node, path, problems, scalars)
            if isinstance(key, (LDict, LList)):
                problems.append(Problem(mark_of(key_node, path), "a mapping key must be a plain value"))
                continue
            if key in out:
                first = out.key_marks[key]
                problems.append(
                    Problem(mark_of(key_node, path), f"duplicate key {key!r} (first at line {first.line})")
                )
                continue
            out[key] = _construct(value_node, path, problems, scalars)
            out.key_marks[key] = mark_of(key_node, path)
            out.value_marks[key] = mark_of(value_node, path)
        return out
    if isinstance(node, yaml.SequenceNode):
        items = LList()
        items.mark, items.item_marks = mark_of(node, path), []
        for item in node.value:
            items.append(_construct(item, path, problems, scalars))
            items.item_marks.append(mark_of(item, path))
        return items
    # Scalars: let PyYAML's safe constructor resolve the tag (int, float, bool, null, str).
    try:
        return scalars.construct_object(node, deep=True)
    except (yaml.YAMLError, ValueError, TypeError, OverflowError) as exc:
        # an unknown tag (`!x`) or a value its explicit tag cannot read (`!!int abc`): a located
        # problem, not a traceback (found by fuzzing)
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        problems.append(Problem(mark_of(node, path), f"cannot read this value: {what}"))
        return None


def loads(text: str, path: str = "<string>") -> Any:
    """Parse YAML text into LDict/LList/scalars; raise SpecError on syntax errors or duplicate keys."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        m = exc.problem_mark or exc.context_mark
        line, col = (m.line + 1, m.column + 1) if m else (1, 1)
        msg = exc.problem or exc.context or "invalid YAML"
        raise SpecError([Problem(Mark(path, line, col), f"YAML syntax error: {msg}")]) from None
    except yaml.reader.ReaderError as exc:  # a character YAML does not allow (binary data): locate it
        before = text[: exc.position]
        line, col = before.count("\n") + 1, exc.position - (before.rfind("\n") + 1) + 1
        ch = exc.character if isinstance(exc.character, int) else ord(exc.character)
        raise SpecError([Problem(Mark(path, line, col),
                                 f"YAML error: unacceptable character #x{ch:04x}: {exc.reason}")]) from None
    except yaml.YAMLError as exc:
        raise SpecError([Problem(Mark(path, 1, 1), f"YAML error: {exc}")]) from None
    if node is None:
        return None
    problems: list[Problem] = []
    value = _construct(node, path, problems, yaml.SafeLoader(""))
    if problems:
        raise SpecError(problems)
    return value


def load(path: str | Path) -> Any:
    """Read and parse a YAML file; an unreadable file is a SpecError at line 1."""
    p = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError([Problem(Mark(p, 1, 1), "file not found")]) from None
    except IsADirectoryError:
        raise SpecError([Problem(Mark(p, 1, 1), "is a directory, expected a YAML file")]) from None
    except UnicodeDecodeError as exc:
        raise SpecError([Problem(Mark(p, 1, 1), f"not a UTF-8 text file ({exc.reason})")]) from None
    except OSError as exc:
        raise SpecError([Problem(Mark(p, 1, 1), f"cannot read: {exc.strerror}")]) from None
    return loads(text, p)


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """' (did you mean "x"?)' when a close match exists, else ''."""
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f' (did you mean "{close[0]}"?)' if close else ""


# ---------------------------------------------------------------------------------------------
# Typed conversion from type hints


def type_name(tp: Any) -> str:
    """A readable name for a type hint, as `screwdrive nodes` and error messages show it."""
    origin = get_origin(tp)
    if tp is type(None):
        return "null"
    if origin is Literal:
        return " | ".join(repr(a) if not isinstance(a, str) else a for a in get_args(tp))
    if origin in (Union, types.UnionType):
        return " | ".join(type_name(a) for a in get_args(tp))
    if origin in (list, tuple):
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            return "[" + ", ".join(type_name(a) for a in args) + "]"
        return f"list[{type_name(args[0])}]" if args else "list"
    if origin is dict:
        k, v = get_args(tp) or (str, Any)
        return f"mapping[{type_name(k)}, {type_name(v)}]"
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return tp.__name__
    if tp is Any:
        return "any"
    return getattr(tp, "__name__", str(tp))


def _describe(value: Any) -> str:
    if isinstance(value, LDict):
        return "a mapping"
    if isinstance(value, LList):
        return "a list"
    if value is None:
        return "null"
    return f"{value!r} ({type(value).__name__})"


@dataclass
class Converter:
    """Converts located YAML values to typed Python values, collecting problems."""

    problems: list[Problem] = field(default_factory=list)

    def error(self, mark: Mark, message: str) -> None:
        self.problems.append(Problem(mark, message))

    def convert(self, value: Any, tp: Any, mark: Mark, what: str) -> Any:
        """Return ``value`` as ``tp``; on mismatch record a problem and return None."""
        origin = get_origin(tp)
        if tp is Any:
            return value
        if tp is type(None):
            if value is None:
                return None
            self.error(mark, f"{what}: expected null, got {_describe(value)}")
            return None
        if origin in (Union, types.UnionType):
            args = get_args(tp)
            if value is None and type(None) in args:
                return None
            for arg in args:
                trial = Converter()
                out = trial.convert(value, arg, mark, what)
                if not trial.problems:
                    return out
            self.error(mark, f"{what}: expected {type_name(tp)}, got {_describe(value)}")
            return None
        if origin is Literal:
            if value in get_args(tp) and not isinstance(value, bool) or (
                isinstance(value, bool) and any(a is value for a in get_args(tp))
            ):
                return value
            choices = [str(a) for a in get_args(tp)]
            self.error(
                mark,
                f"{what}: expected one of {', '.join(choices)}, got {_describe(value)}"
                + did_you_mean(str(value), choices),
            )
            return None
        if tp is bool:
            if isinstance(value, bool):
                return value
            self.error(mark, f"{what}: expected true or false, got {_describe(value)}")
            return None
        if tp is int:
            if isinstance(value, int) and not isinstance(value, bool):
                return value
            self.error(mark, f"{what}: expected an integer, got {_describe(value)}")
            return None
        if tp is float:
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return float(value)
            self.error(mark, f"{what}: expected a number, got {_describe(value)}")
            return None
        if tp is str:
            if isinstance(value, str):
                return value
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return str(value)  # hole ids like 1 read as ints; names are strings
            self.error(mark, f"{what}: expected a string, got {_describe(value)}")
            return None
        if origin in (list, tuple):
            if not isinstance(value, list):
                self.error(mark, f"{what}: expected {type_name(tp)}, got {_describe(value)}")
                return None
            args = get_args(tp)
            marks = value.item_marks if isinstance(value, LList) else [mark] * len(value)
            if origin is tuple and args and args[-1] is not Ellipsis:
                if len(value) != len(args):
                    self.error(mark, f"{what}: expected {len(args)} items, got {len(value)}")
                    return None
                triples = enumerate(zip(value, args, marks, strict=True))
                return tuple(self.convert(v, a, m, f"{what}[{i}]") for i, (v, a, m) in triples)
            item_tp = args[0] if args else Any
            pairs = enumerate(zip(value, marks, strict=False))
            items = [self.convert(v, item_tp, m, f"{what}[{i}]") for i, (v, m) in pairs]
            return tuple(items) if origin is tuple else items
        if origin is dict:
            if not isinstance(value, dict):
                self.error(mark, f"{what}: expected a mapping, got {_describe(value)}")
                return None
            ktp, vtp = get_args(tp) or (str, Any)
            out = {}
            for k, v in value.items():
                km = value.key_mark(k) if isinstance(value, LDict) else mark
                vm = value.value_mark(k) if isinstance(value, LDict) else mark
                out[self.convert(k, ktp, km, f"{what} key")] = self.convert(v, vtp, vm, f"{what}.{k}")
            return out
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            if not isinstance(value, dict):
                self.error(mark, f"{what}: expected a mapping ({type_name(tp)}), got {_describe(value)}")
                return None
            return self.dataclass(tp, value, what, mark)
        if isinstance(tp, type) and isinstance(value, tp):
            return value
        self.error(mark, f"{what}: expected {type_name(tp)}, got {_describe(value)}")
        return None

    def dataclass(self, cls: type, mapping: dict, what: str, mark: Mark | None = None) -> Any:
        """Build dataclass ``cls`` from ``mapping``: unknown, missing and mistyped fields are problems."""
        mark = getattr(mapping, "mark", mark) or Mark("<unknown>", 1, 1)
        hints = get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
        kwargs: dict[str, Any] = {}
        ok = True
        for key, value in mapping.items():
            km = mapping.key_mark(key) if isinstance(mapping, LDict) else mark
            vm = mapping.value_mark(key) if isinstance(mapping, LDict) else mark
            if key not in fields:
                self.error(km, f"{what}: unknown parameter {key!r}" + did_you_mean(key, fields))
                ok = False
                continue
            before = len(self.problems)
            kwargs[key] = self.convert(value, hints[key], vm, f"{what}.{key}" if what else str(key))
            ok = ok and len(self.problems) == before
        for name, f in fields.items():
            no_default = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            if name not in mapping and no_default:
                self.error(mark, f"{what}: missing required parameter {name!r} ({type_name(hints[name])})")
                ok = False
        if not ok:
            return None
        try:
            return cls(**kwargs)
        except (ValueError, TypeError) as exc:  # __post_init__ checks of ranges and relations
            self.error(mark, f"{what}: {exc}")
            return None


def parse(cls: type, mapping: Any, what: str, mark: Mark) -> Any:
    """Convert one mapping to ``cls`` or raise SpecError with every problem found."""
    conv = Converter()
    out = conv.convert(mapping, cls, mark, what)
    if conv.problems:
        raise SpecError(conv.problems)
    return out


def plain(value: Any) -> Any:
    """Strip location info: LDict/LList to dict/list, recursively (for JSON and hashing)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [plain(v) for v in value]
    return value


def schema_rows(cls: type) -> list[tuple[str, str, str]]:
    """(name, type, default) for each init field of a dataclass schema, for `screwdrive nodes`."""
    hints = get_type_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if f.default is not dataclasses.MISSING:
            default = repr(f.default) if not isinstance(f.default, str) else f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = repr(f.default_factory())
        else:
            default = "(required)"
        rows.append((f.name, type_name(hints[f.name]), default))
    return rows


__all__ = [
    "LDict",
    "LList",
    "Mark",
    "Problem",
    "SpecError",
    "Converter",
    "did_you_mean",
    "load",
    "loads",
    "parse",
    "plain",
    "schema_rows",
    "type_name",
]
