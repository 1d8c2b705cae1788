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
import math
import re
import types
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin, get_type_hints

import yaml

from screwdrive.spec.composing import BoundedLoader, Refused
from screwdrive.spec.errors import UserError
from screwdrive.spec.reading import UnreadableFile, read_text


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


def _compose(text: str) -> yaml.Node | None:
    """The one document of ``text`` as a node tree, within the limits of ``spec.composing``."""
    loader = BoundedLoader(text)
    try:
        return loader.get_single_node()
    finally:
        loader.dispose()


def loads(text: str, path: str = "<string>") -> Any:
    """Parse YAML text into LDict/LList/scalars; raise SpecError on syntax errors, duplicate keys,
    and files past the composer's limits (nesting depth, alias uses, expanded size)."""
    try:
        node = _compose(text)
    except Refused as exc:
        raise SpecError([Problem(Mark(path, exc.mark.line + 1, exc.mark.column + 1),
                                 f"refused: {exc.message}")]) from None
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


class FileError(SpecError):
    """A file not read at all (missing, not a regular file, too large, not UTF-8): one problem at
    its line 1, and the bare ``reason``, so a file that names it (an include) can say it there."""

    def __init__(self, path: str, reason: str):
        self.path, self.reason = path, reason
        super().__init__([Problem(Mark(path, 1, 1), reason)])


def load(path: str | Path) -> Any:
    """Read (``spec.reading``: regular files up to a size limit) and parse a YAML file; a file that
    cannot be read is a FileError at its line 1."""
    p = str(path)
    try:
        text = read_text(path)
    except UnreadableFile as exc:
        raise FileError(p, exc.reason) from None
    return loads(text, p)


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """' (did you mean "x"?)' when a close match exists, else ''."""
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f' (did you mean "{close[0]}"?)' if close else ""


# ---------------------------------------------------------------------------------------------
# Value ranges: declared on fields as ``Annotated[float, Range(gt=0)]``


@dataclass(frozen=True)
class Range:
    """Bounds of a number field, declared in its type hint: ``Annotated[float, Range(gt=0)]``.

    The converter checks them after the type (a number is finite before it is compared), so a value
    out of range is a located problem at load instead of a misbehaving device mid-cycle. One
    mechanism for every schema, so ``screwdrive nodes`` can show the bounds with the type.
    """

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def violated(self, value: float) -> bool:
        return ((self.gt is not None and not value > self.gt) or (self.ge is not None and not value >= self.ge)
                or (self.lt is not None and not value < self.lt) or (self.le is not None and not value <= self.le))

    def __str__(self) -> str:
        parts = [f"{op} {_num(bound)}" for op, bound in ((">", self.gt), (">=", self.ge), ("<", self.lt),
                                                          ("<=", self.le)) if bound is not None]
        return " and ".join(parts)


def _num(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


#: Shorthands for the ranges most fields need (use them in every schema, so bounds read alike).
Positive = Annotated[float, Range(gt=0)]
NonNegative = Annotated[float, Range(ge=0)]
PositiveInt = Annotated[int, Range(ge=1)]
NonNegativeInt = Annotated[int, Range(ge=0)]
Port = Annotated[int, Range(ge=1, le=65535)]

#: What a schema's ``spec_check`` yields: (field name, message), located at that field's value; the
#: message names the field ("times must be ..."), as a ``__post_init__`` error would.
Invalid = tuple[str, str]


def ordered(obj: Any, low: str, high: str, *, strict: bool = True) -> list[Invalid]:
    """The problem of a window whose ``low`` field is not below its ``high`` field (either may be None:
    an open end), for a schema's ``spec_check``."""
    lo, hi = getattr(obj, low), getattr(obj, high)
    if lo is None or hi is None or (lo < hi if strict else lo <= hi):
        return []
    return [(high, f"{high} ({_num(hi)}) must be {'>' if strict else '>='} {low} ({_num(lo)})")]


#: A name that becomes a file or folder name (a variant, a scenario): no separators, no leading dot.
SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot name a folder under runs/ (it would point elsewhere), or None when it can."""
    if SAFE_NAME.match(name) and ".." not in name:
        return None
    return (f"{name!r} is not a usable name (it names an output folder): letters, digits, '_', '.', '-', "
            "starting with a letter or digit, no '..'")


def _unwrap(tp: Any) -> tuple[Any, tuple[Range, ...]]:
    """(the bare type, its declared ranges) of a possibly ``Annotated`` hint."""
    if get_origin(tp) is Annotated:
        base, *extras = get_args(tp)
        return base, tuple(e for e in extras if isinstance(e, Range))
    return tp, ()


# ---------------------------------------------------------------------------------------------
# Typed conversion from type hints


def type_name(tp: Any) -> str:
    """A readable name for a type hint, as `screwdrive nodes` and error messages show it."""
    if get_origin(tp) is Annotated:  # the bare type: ranges are said by the error that breaks them
        return type_name(_unwrap(tp)[0])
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
        """Return ``value`` as ``tp``; on mismatch record a problem and return None.

        Floats must be finite (NaN passes every comparison, so it would silently disable a limit);
        ranges declared with ``Annotated[..., Range(...)]`` are checked after the type."""
        if get_origin(tp) is Annotated:
            base, ranges = _unwrap(tp)
            before = len(self.problems)
            out = self.convert(value, base, mark, what)
            if len(self.problems) == before and isinstance(out, (int, float)) and not isinstance(out, bool):
                for r in ranges:
                    if r.violated(out):
                        self.error(mark, f"{what} must be {r}, got {_num(out)}")
                        return None
            return out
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
            # No arm takes it. One whose kind matches (a number for `float | None`, a mapping for a
            # dataclass) says what is wrong inside: "expected a finite number", not "expected float | null".
            for arg in args:
                if _shape_matches(value, arg):
                    return self.convert(value, arg, mark, what)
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
                try:
                    number = float(value)
                except OverflowError:  # an integer too large for a float
                    number = math.inf
                if math.isfinite(number):
                    return number
                self.error(mark, f"{what}: expected a finite number, got {_num(number)}")
                return None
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
        hints = get_type_hints(cls, include_extras=True)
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
            obj = cls(**kwargs)
        except (ValueError, TypeError) as exc:  # __post_init__ checks of ranges and relations
            self.error(mark, f"{what}: {exc}")
            return None
        # The validator hook: relations between fields (an ordered window), each at its field's value.
        check = getattr(obj, "spec_check", None)
        problems = list(check()) if callable(check) else []
        for name, message in problems:
            at = mapping.value_mark(name) if isinstance(mapping, LDict) and name in mapping else mark
            self.error(at, f"{what}: {message}" if what else message)
        return None if problems else obj


    def scalar_fields(self, cls: type, mapping: dict, what: str) -> None:
        """Check the scalar fields (numbers, strings, flags) of ``mapping`` against dataclass ``cls``,
        their ranges included, and leave the rest to its owner: a device's ``options:`` are read by
        its adapter (which knows their aliases and structured forms), but a port or a timeout out of
        range must still be found at load, at its line."""
        hints = get_type_hints(cls, include_extras=True)
        names = {f.name for f in dataclasses.fields(cls) if f.init}
        for key, value in mapping.items():
            if key in names and _is_scalar(hints[key]):
                vm = mapping.value_mark(key) if isinstance(mapping, LDict) else getattr(mapping, "mark", None)
                self.convert(value, hints[key], vm or Mark("<unknown>", 1, 1), f"{what}.{key}")


def _is_scalar(tp: Any) -> bool:
    tp, _ = _unwrap(tp)
    if get_origin(tp) in (Union, types.UnionType):
        return all(_is_scalar(a) for a in get_args(tp))
    return tp in (float, int, bool, str, type(None))


def _shape_matches(value: Any, tp: Any) -> bool:
    """Whether ``value`` is of the kind ``tp`` reads (numbers for float, a mapping for a dataclass),
    whatever is wrong with it inside."""
    tp, _ = _unwrap(tp)
    origin = get_origin(tp)
    is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is float:
        return is_number
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if origin in (list, tuple):
        return isinstance(value, list)
    if origin is dict or (isinstance(tp, type) and dataclasses.is_dataclass(tp)):
        return isinstance(value, dict)
    return False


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
    hints = get_type_hints(cls, include_extras=True)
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
    "Invalid",
    "LDict",
    "LList",
    "Mark",
    "NonNegative",
    "NonNegativeInt",
    "Port",
    "Positive",
    "PositiveInt",
    "Problem",
    "Range",
    "SpecError",
    "FileError",
    "Converter",
    "did_you_mean",
    "load",
    "loads",
    "name_problem",
    "ordered",
    "parse",
    "plain",
    "schema_rows",
    "type_name",
]
