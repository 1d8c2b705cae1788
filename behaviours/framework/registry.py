"""Node declarations: every YAML node type declares its name, kind, typed parameters and ports.

Like BehaviorTree.CPP's ports, a declaration lets a tree be checked before it runs: the loader
checks parameters against the schema, and ``screwdrive nodes`` prints the same declarations, so
the list of nodes cannot drift from the code.

``@register`` only *annotates* a class (no module-level registry is mutated); the executive
collects annotated classes from the modules it knows into a ``Registry`` instance.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Literal, TypeVar

NodeKind = Literal["leaf", "decorator", "composite"]
C = TypeVar("C", bound=type)


class NodeParams:
    """Base of parameter schemas; subclasses become frozen dataclasses automatically.

    Declare fields with type hints and defaults; don't add ``@dataclass`` yourself. A
    ``__post_init__`` may raise ValueError for range checks: the loader reports its message at the
    node's line.
    """

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "__dataclass_fields__" not in cls.__dict__:
            dataclasses.dataclass(frozen=True)(cls)


class NoParams(NodeParams):
    """A node without parameters."""


@dataclass(frozen=True)
class NodeSpec:
    """The declaration of one YAML node type.

    ``build`` is called as ``build(name, params, ctx)`` for a leaf, ``build(name, child, params,
    ctx)`` for a decorator and ``build(name, children, params, ctx)`` for a composite.
    ``reads``/``writes`` are the blackboard keys (ports) the node uses.
    """

    name: str
    kind: NodeKind
    params: type
    build: Callable[..., Any]
    doc: str
    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()
    category: str = ""


def first_line(doc: str | None) -> str:
    return (inspect.cleandoc(doc).splitlines() or [""])[0] if doc else ""


def _builder(cls: type, kind: NodeKind) -> Callable[..., Any]:
    """The ``NodeSpec.build`` of a class: its constructor called the way its kind is built."""
    if kind == "leaf":
        def build_leaf(node_name: str, p: NodeParams, ctx: Any) -> Any:
            return cls(name=node_name, params=p, ctx=ctx)
        return build_leaf
    if kind == "decorator":
        def build_decorator(node_name: str, child: Any, p: NodeParams, ctx: Any) -> Any:
            return cls(name=node_name, child=child, params=p, ctx=ctx)
        return build_decorator

    def build_composite(node_name: str, children: list[Any], p: NodeParams, ctx: Any) -> Any:
        return cls(name=node_name, children=children, params=p, ctx=ctx)
    return build_composite


def node_spec(cls: type) -> NodeSpec | None:
    """The declaration ``@register`` put on ``cls`` itself (not one inherited from a base), if any."""
    spec = vars(cls).get("NODE_SPEC")
    return spec if isinstance(spec, NodeSpec) else None


def register(name: str, *, kind: NodeKind = "leaf", reads: Iterable[str] = (), writes: Iterable[str] = (),
             category: str = "") -> Callable[[C], C]:
    """Declare a behaviour class as YAML node ``name``; its nested ``Params`` class is the schema."""

    def annotate(cls: C) -> C:
        params = getattr(cls, "Params", NoParams)
        if not dataclasses.is_dataclass(params):
            raise TypeError(f"{cls.__name__}.Params must be a NodeParams subclass")
        spec = NodeSpec(name, kind, params, _builder(cls, kind), first_line(cls.__doc__), tuple(reads),
                        tuple(writes), category or cls.__module__.rsplit(".", 1)[-1])
        setattr(cls, "NODE_SPEC", spec)  # noqa: B010 - not a declared attribute; node_spec() reads it typed
        return cls

    return annotate


def attach_ports(behaviour: Any) -> Any:
    """A blackboard client with exactly the access the node declares (its ports): READ for each
    key in ``reads``, WRITE for each in ``writes``. py_trees then refuses any other access, so a
    node cannot use a key that ``screwdrive nodes`` does not show."""
    from py_trees.common import Access

    spec: NodeSpec = type(behaviour).NODE_SPEC
    client = behaviour.attach_blackboard_client(name=behaviour.name)
    for key in spec.reads:
        if key not in spec.writes:
            client.register_key(key, access=Access.READ)
    for key in spec.writes:
        client.register_key(key, access=Access.WRITE)
    return client


class Registry:
    """The node types a loader accepts, by YAML name."""

    def __init__(self, specs: Iterable[NodeSpec] = ()) -> None:
        self._specs: dict[str, NodeSpec] = {}
        for spec in specs:
            self.add(spec)

    def add(self, spec: NodeSpec) -> None:
        if spec.name in self._specs:
            raise ValueError(f"node type {spec.name!r} is declared twice")
        self._specs[spec.name] = spec

    def add_module(self, module: ModuleType) -> None:
        """Add every class in ``module`` that ``@register`` annotated (in definition order)."""
        for obj in vars(module).values():
            spec = node_spec(obj) if inspect.isclass(obj) and obj.__module__ == module.__name__ else None
            if spec is not None:
                self.add(spec)

    def get(self, name: str) -> NodeSpec | None:
        return self._specs.get(name)

    def names(self) -> list[str]:
        return list(self._specs)

    def specs(self) -> list[NodeSpec]:
        return list(self._specs.values())

    def __contains__(self, name: object) -> bool:
        return name in self._specs
