"""Tree files (YAML) -> checked node descriptions -> real py_trees trees.

Two phases, so a tree can be checked before anything is built or run:

1. ``load_variant(path, overrides, registry)`` reads the variant file and its includes, resolves
   ``$name`` parameters, checks every node type, parameter, child count and include, and
   returns a ``Variant`` holding ``NodeDesc`` objects. *All* problems of all files are raised
   together as one ``SpecError`` (``path:line:col: message`` each).
2. ``build_tree(variant, ctx)`` instantiates the py_trees behaviours, composites and decorators.

File format (see README, "Tree files"):

- a node is a mapping with exactly one key, its type; the value holds ``name`` (optional), the
  node's parameters, and ``children:`` (composites) or ``child:`` (decorators);
- ``include: subtrees/x.yaml`` (path relative to the including file, else a shipped file of that
  relative path) with optional
  ``with: {param: value}`` and ``name:`` reuses a subtree file (``parameters:`` + ``tree:``);
- the variant file's top level: ``variant``, ``part``, ``cell``, ``parameters``, ``tree``
  (and ``description``); ``$name`` in any parameter value refers to a parameter, ``$$`` is a
  literal dollar; ``--set name=value`` overrides a top-level parameter.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import py_trees
import yaml

from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.framework.registry import NodeSpec, Registry
from screwdrive.perception.part import Part, load_part
from screwdrive.spec import schema
from screwdrive.spec.schema import Converter, LDict, LList, Mark, Problem, SpecError, did_you_mean
from screwdrive.trees import trees_root

VARIANT_KEYS = ("variant", "description", "part", "cell", "parameters", "tree")
SUBTREE_KEYS = ("description", "parameters", "tree")
INCLUDE_KEYS = ("include", "with", "name")
_REF = re.compile(r"^\$([A-Za-z_][A-Za-z0-9_]*)$")
# Each file is bounded in depth by spec.composing, but a chain of includes adds up: checking one
# node recurses a few frames per level, so a long chain would exhaust Python's recursion limit.
MAX_INCLUDE_DEPTH = 6


@dataclass
class NodeDesc:
    """A checked node: its declaration, resolved parameters and children."""

    spec: NodeSpec
    name: str
    params: Any
    mark: Mark
    children: list[NodeDesc] = field(default_factory=list)
    source: Any = None  # the parameters as written ($refs resolved), with their marks for later checks

    def walk(self):
        yield self
        for c in self.children:
            yield from c.walk()


@dataclass
class Variant:
    """A checked variant file."""

    path: Path
    variant: str
    description: str
    part: Path | None
    cell: Path | None
    parameters: dict[str, Any]
    root: NodeDesc
    files: list[Path]  # the variant file and every included file
    part_model: Part | None = None  # the part file read (None without `part:`)

    @property
    def node_count(self) -> int:
        return sum(1 for _ in self.root.walk())


@dataclass
class _Scope:
    """Parameter values visible in one file (a subtree sees its own parameters only)."""

    values: dict[str, Any]
    marks: dict[str, Mark]


def parse_override(text: str) -> tuple[str, Any]:
    """``name=value`` -> (name, value); the value is read as a YAML scalar (3 -> int, true -> bool)."""
    if "=" not in text:
        raise ValueError(f"--set {text!r}: expected name=value")
    name, raw = text.split("=", 1)
    name = name.strip()
    if not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", name):
        raise ValueError(f"--set {text!r}: {name!r} is not a parameter name")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return name, value


def _compatible(default: Any, value: Any) -> bool:
    if default is None or value is None:
        return True
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, (int, float)):
        return isinstance(value, (int, float))
    return isinstance(value, type(default))


class _Loader:
    def __init__(self, registry: Registry):
        self.registry = registry
        self.problems: list[Problem] = []
        self.files: list[Path] = []

    def error(self, mark: Mark, message: str) -> None:
        self.problems.append(Problem(mark, message))

    # -- parameters ---------------------------------------------------------------------------
    def substitute(self, value: Any, mark: Mark, scope: _Scope) -> Any:
        """Replace ``$name`` references (whole values) recursively, keeping location info."""
        if isinstance(value, str):
            m = _REF.match(value)
            if m:
                ref = m.group(1)
                if ref not in scope.values:
                    self.error(mark, f"undefined parameter ${ref}" + did_you_mean(ref, scope.values)
                               + (" (declare it under parameters:)" if not scope.values else ""))
                    return None
                return scope.values[ref]
            if value.startswith("$$"):
                return value[1:]
            return value
        if isinstance(value, LDict):
            out = LDict()
            out.mark, out.key_marks, out.value_marks = value.mark, dict(value.key_marks), dict(value.value_marks)
            for k, v in value.items():
                out[k] = self.substitute(v, value.value_mark(k), scope)
            return out
        if isinstance(value, LList):
            items = LList(self.substitute(v, value.item_mark(i), scope) for i, v in enumerate(value))
            items.mark, items.item_marks = value.mark, list(value.item_marks)
            return items
        return value

    def parameters_block(self, data: LDict) -> _Scope:
        block = data.get("parameters")
        if block is None:
            return _Scope({}, {})
        if not isinstance(block, LDict):
            self.error(data.value_mark("parameters"), "parameters: expected a mapping of name: default")
            return _Scope({}, {})
        values, marks = {}, {}
        for name, default in block.items():
            if not isinstance(name, str) or not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", name):
                self.error(block.key_mark(name), f"parameters: {name!r} is not a valid parameter name")
                continue
            # A file's defaults are literal (no $refs), so a subtree means the same wherever it is
            # included; the includer changes them only through `with:`.
            values[name] = schema.plain(default) if isinstance(default, (LDict, LList)) else default
            marks[name] = block.key_mark(name)
        return _Scope(values, marks)

    # -- files --------------------------------------------------------------------------------
    def read(self, path: Path, at: Mark | None) -> LDict | None:
        try:
            data = schema.load(path)
        except schema.FileError as exc:
            # an include that cannot be read (missing, a FIFO, a device, too large): say so at the
            # include, where the user named it, not at line 1 of a file that has no lines
            if at is None:
                self.problems.extend(exc.problems)
            elif exc.reason == "file not found":
                self.error(at, f"include file not found: {path}")
            else:
                self.error(at, f"cannot include {path}: {exc.reason}")
            return None
        except SpecError as exc:
            self.problems.extend(exc.problems)
            return None
        if not isinstance(data, LDict):
            self.error(getattr(data, "mark", Mark(str(path), 1, 1)),
                       "expected a mapping at the top of the file (variant:, parameters:, tree:)")
            return None
        self.files.append(path)
        return data

    def check_keys(self, data: LDict, allowed: tuple[str, ...], what: str) -> None:
        for key in data:
            if key not in allowed:
                self.error(data.key_mark(key), f"{what}: unknown key {key!r}" + did_you_mean(str(key), allowed)
                           + f"; expected {', '.join(allowed)}")

    # -- nodes --------------------------------------------------------------------------------
    def node(self, value: Any, mark: Mark, scope: _Scope, file: Path, stack: tuple[Path, ...]) -> NodeDesc | None:
        if not isinstance(value, LDict) or not value:
            self.error(mark, "a node must be a mapping with one key, its type (for example `sequence:`)")
            return None
        if "include" in value:
            return self.include(value, scope, file, stack)
        if len(value) != 1:
            keys = ", ".join(map(str, value))
            self.error(value.mark, f"a node has exactly one key, its type; found {len(value)} ({keys})"
                       " — indent parameters under the type")
            return None
        type_name, body = next(iter(value.items()))
        type_mark = value.key_mark(type_name)
        spec = self.registry.get(str(type_name))
        if spec is None:
            hint = did_you_mean(str(type_name), self.registry.names())
            self.error(type_mark, f"unknown node type {type_name!r}{hint} (`screwdrive nodes` lists them)")
            return None
        if body is None:
            body = LDict()
            body.mark, body.key_marks, body.value_marks = value.value_mark(type_name), {}, {}
        if not isinstance(body, LDict):
            self.error(value.value_mark(type_name), f"{type_name}: expected a mapping of parameters, got {body!r}")
            return None
        params_src = LDict()
        params_src.mark, params_src.key_marks, params_src.value_marks = body.mark, {}, {}
        name = None
        children_raw, child_raw = None, None
        for k, v in body.items():
            if k == "name":
                name = self.substitute(v, body.value_mark(k), scope)
            elif k == "children":
                children_raw = (v, body.value_mark(k), body.key_mark(k))
            elif k == "child":
                child_raw = (v, body.value_mark(k), body.key_mark(k))
            else:
                params_src[k] = v
                params_src.key_marks[k], params_src.value_marks[k] = body.key_mark(k), body.value_mark(k)
        if name is not None and not isinstance(name, (str, int, float)):
            self.error(body.value_mark("name"), f"{type_name}: name must be a string")
            name = None
        children = self.children_of(spec, type_name, type_mark, children_raw, child_raw, scope, file, stack)
        before = len(self.problems)
        params_src = self.substitute(params_src, body.mark, scope)
        if len(self.problems) > before:  # an undefined $ref: its type error would only repeat it
            return None
        conv = Converter()
        params = conv.dataclass(spec.params, params_src, str(type_name), body.mark)
        self.problems.extend(conv.problems)
        if params is None or children is None:
            return None
        return NodeDesc(spec, str(name) if name is not None else "", params, type_mark, children, params_src)

    def children_of(self, spec, type_name, type_mark, children_raw, child_raw, scope, file, stack):
        if spec.kind == "leaf":
            for raw in (children_raw, child_raw):
                if raw is not None:
                    self.error(raw[2], f"{type_name} is a leaf: it takes no children")
            return []
        if spec.kind == "decorator":
            if children_raw is not None:
                v, vm, km = children_raw
                n = len(v) if isinstance(v, list) else 0
                self.error(km, f"decorator {type_name} takes exactly one `child:`, got `children:` with {n}")
                return None
            if child_raw is None:
                self.error(type_mark, f"decorator {type_name} needs exactly one child (`child:`)")
                return None
            v, vm, _ = child_raw
            if isinstance(v, LList):
                self.error(vm, f"decorator {type_name} needs exactly one child, got a list of {len(v)}")
                return None
            child = self.node(v, vm, scope, file, stack)
            return [child] if child is not None else None
        # composite
        if child_raw is not None:
            self.error(child_raw[2], f"composite {type_name} takes `children:` (a list), not `child:`")
            return None
        if children_raw is None:
            self.error(type_mark, f"composite {type_name} has no children")
            return None
        v, vm, _ = children_raw
        if not isinstance(v, LList):
            self.error(vm, f"composite {type_name}: children must be a list of nodes")
            return None
        if not v:
            self.error(vm, f"composite {type_name} has no children")
            return None
        out = [self.node(item, v.item_mark(i), scope, file, stack) for i, item in enumerate(v)]
        return None if any(c is None for c in out) else out

    def include(self, value: LDict, scope: _Scope, file: Path, stack: tuple[Path, ...]) -> NodeDesc | None:
        for key in value:
            if key not in INCLUDE_KEYS:
                self.error(value.key_mark(key), f"include: unknown key {key!r}" + did_you_mean(str(key), INCLUDE_KEYS)
                           + "; expected include, with, name")
        target = value["include"]
        tmark = value.value_mark("include")
        if not isinstance(target, str) or not target:
            self.error(tmark, "include: expected a file path (relative to this file)")
            return None
        path = resolve_relative(file, target)
        if path in stack:
            chain = " -> ".join(p.name for p in (*stack, path))
            self.error(tmark, f"include cycle: {chain}")
            return None
        if len(stack) > MAX_INCLUDE_DEPTH:  # stack[0] is the variant file
            self.error(tmark, f"includes nested too deep: more than {MAX_INCLUDE_DEPTH} levels of include")
            return None
        data = self.read(path, tmark)
        if data is None:
            return None
        self.check_keys(data, SUBTREE_KEYS, "subtree")
        sub = self.parameters_block(data)
        with_block = value.get("with")
        if with_block is not None:
            if not isinstance(with_block, LDict):
                self.error(value.value_mark("with"), "include: `with:` expected a mapping of parameter: value")
            else:
                with_block = self.substitute(with_block, with_block.mark, scope)
                for k, v in with_block.items():
                    if k not in sub.values:
                        self.error(with_block.key_mark(k), f"include {target}: the subtree has no parameter {k!r}"
                                   + did_you_mean(str(k), sub.values))
                        continue
                    sub.values[k] = schema.plain(v)
        for k, v in sub.values.items():
            if v is None and not (isinstance(with_block, LDict) and k in with_block):
                self.error(tmark, f"include {target}: parameter {k!r} has no default; give it under `with:`")
        if "tree" not in data:
            self.error(data.mark, "subtree: missing key 'tree'")
            return None
        node = self.node(data["tree"], data.value_mark("tree"), sub, path, (*stack, path))
        if node is not None and "name" in value:
            node.name = str(value["name"])
        return node


def resolve_relative(file: Path, target: str) -> Path:
    """A path in a tree file: relative to that file; if nothing is there, a shipped file of the same
    relative path (so an integrator's variant in its own project can include
    ``subtrees/screw_hole.yaml`` or use ``cells/sim.yaml`` without copying them)."""
    local = _resolved(file.parent / target)
    # lexists: a dangling link or a symlink loop is something there, for the reader to refuse
    if os.path.lexists(local) or Path(target).is_absolute():
        return local
    shipped = _resolved(trees_root() / target)
    return shipped if shipped.exists() else local


def _resolved(path: Path) -> Path:
    """``path`` with its symlinks resolved; made absolute only when they loop (Python < 3.13 raises
    RuntimeError there), so the bounded reader reports the loop at the place that names it."""
    try:
        return path.resolve()
    except (RuntimeError, OSError):
        return Path(os.path.abspath(path))


def _default_names(node: NodeDesc) -> None:
    """Give unnamed nodes a readable name, unique among their siblings (the tracer needs paths)."""
    if not node.name:
        node.name = node.spec.name.replace("_", " ").title().replace(" ", "")
    seen: dict[str, int] = {}
    for child in node.children:
        _default_names(child)
        if child.name in seen:
            seen[child.name] += 1
            child.name = f"{child.name} #{seen[child.name]}"
        else:
            seen[child.name] = 1


def load_variant(path: str | Path, overrides: dict[str, Any] | None = None,
                 registry: Registry | None = None) -> Variant:
    """Read and check a variant file with its includes; raise SpecError listing every problem."""
    if registry is None:
        from screwdrive.executive.tree.catalogue import default_registry

        registry = default_registry()
    path = Path(path).resolve() if Path(path).exists() else Path(path)
    loader = _Loader(registry)
    data = loader.read(path, None)
    if data is None:
        raise SpecError(loader.problems)
    loader.check_keys(data, VARIANT_KEYS, "variant file")
    scope = loader.parameters_block(data)
    for name, value in (overrides or {}).items():
        if name not in scope.values:
            loader.error(Mark(str(path), 1, 1), f"--set {name}: the tree has no parameter {name!r}"
                         + did_you_mean(name, scope.values))
        elif not _compatible(scope.values[name], value):
            loader.error(scope.marks[name], f"--set {name}={value!r}: expected a value like the default "
                         f"{scope.values[name]!r}")
        elif isinstance(value, float) and not math.isfinite(value):  # NaN passes every range check
            loader.error(scope.marks[name], f"--set {name}={value!r}: expected a finite number")
        else:
            scope.values[name] = value
    variant_name = data.get("variant")
    if not isinstance(variant_name, str) or not variant_name:
        loader.error(data.value_mark("variant") if "variant" in data else data.mark,
                     "variant file: `variant:` (the product variant's name) is required")
        variant_name = ""  # never used: the problem raises SpecError before the Variant is made
    elif (bad_name := schema.name_problem(variant_name)) is not None:  # it names runs/<variant>-...
        loader.error(data.value_mark("variant"), f"variant: {bad_name}")
    refs: dict[str, Path | None] = {}
    for key in ("part", "cell"):
        raw = data.get(key)
        if raw is None:
            refs[key] = None
            continue
        raw = loader.substitute(raw, data.value_mark(key), scope)
        if not isinstance(raw, str):
            loader.error(data.value_mark(key), f"{key}: expected a file path")
            refs[key] = None
            continue
        p = resolve_relative(path, raw)
        if not p.is_file():
            loader.error(data.value_mark(key), f"{key} file not found: {raw} (looked for {p})")
        refs[key] = p
    part = None
    if refs["part"] is not None and refs["part"].is_file():
        try:  # checked here too, so `validate` says what `run` would refuse
            part = load_part(refs["part"])
        except SpecError as exc:
            loader.problems.extend(exc.problems)
    root = None
    if "tree" not in data:
        loader.error(data.mark, "variant file: missing key 'tree'")
    else:
        root = loader.node(data["tree"], data.value_mark("tree"), scope, path, (path,))
    if root is not None:
        for desc in root.walk():
            if desc.spec.name == "for_each_hole":
                _check_holes(loader, desc, part)
    if loader.problems or root is None:
        raise SpecError(loader.problems or [Problem(data.mark, "the tree could not be built")])
    _default_names(root)
    return Variant(path, variant_name, str(data.get("description") or ""), refs["part"], refs["cell"],
                   scope.values, root, loader.files, part)


def _check_holes(loader: _Loader, desc: NodeDesc, part: Part | None) -> None:
    """for_each_hole's ``holes:`` names each hole once, ``overrides:`` only holes it screws, and
    both only holes of the tree's part (when the tree has one)."""
    src = desc.source if isinstance(desc.source, LDict) else LDict()
    holes, overrides = desc.params.holes, desc.params.overrides
    known = part.hole_ids if part is not None else None
    part_name = part.name if part is not None else ""

    def problem(hole: str) -> str | None:
        if known is not None and hole not in known:
            return (f"for_each_hole: part {part_name} has no hole {hole!r}" + did_you_mean(hole, known)
                    + f" (its holes: {', '.join(known)})")
        if holes is not None and hole not in holes:
            return f"for_each_hole: overrides hole {hole!r}, which is not in holes: ({', '.join(holes)})"
        return None

    raw = src.get("holes")
    seen: set[str] = set()
    for i, hole in enumerate(holes or []):
        at = raw.item_mark(i) if isinstance(raw, LList) else src.value_mark("holes")
        if hole in seen:
            loader.error(at, f"for_each_hole: hole {hole!r} listed twice (a hole is screwed once)")
        elif known is not None and hole not in known:
            loader.error(at, problem(hole) or "")
        seen.add(hole)
    raw_over = src.get("overrides")
    for hole in overrides:
        if (message := problem(hole)) is not None:
            at = src.value_mark("overrides")
            if isinstance(raw_over, LDict):
                at = next((raw_over.key_mark(k) for k in raw_over if str(k) == hole), at)
            loader.error(at, message)


def build_node(desc: NodeDesc, ctx: Context) -> py_trees.behaviour.Behaviour:
    kind = desc.spec.kind
    if kind == "leaf":
        return desc.spec.build(desc.name, desc.params, ctx)
    if kind == "decorator":
        return desc.spec.build(desc.name, build_node(desc.children[0], ctx), desc.params, ctx)
    return desc.spec.build(desc.name, [build_node(c, ctx) for c in desc.children], desc.params, ctx)


def build_tree(variant: Variant, ctx: Context) -> py_trees.trees.BehaviourTree:
    """Instantiate the checked variant as a py_trees BehaviourTree."""
    return py_trees.trees.BehaviourTree(root=build_node(variant.root, ctx))
