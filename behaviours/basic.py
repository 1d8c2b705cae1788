"""General-purpose leaves: fixed statuses, tick counting and blackboard access.

Thin wrappers of py_trees' own behaviours where one exists, declared with a schema so trees can
use them (the demo tree, tests, and integrators' glue logic).
"""

from __future__ import annotations

import operator
from typing import Any, Literal

import py_trees
from py_trees.common import ComparisonExpression, Status

from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.framework.registry import NodeParams, NodeSpec, NoParams
from screwdrive.spec.schema import NonNegativeInt

#: A tree file's status words, for every node type that takes one (leaves here, decorators in the tree room).
STATUSES = {"success": Status.SUCCESS, "failure": Status.FAILURE, "running": Status.RUNNING}
#: A tree file's comparison words, for blackboard checks and guards.
COMPARISONS = {"eq": operator.eq, "ne": operator.ne, "lt": operator.lt, "le": operator.le, "gt": operator.gt,
               "ge": operator.ge}
Op = Literal["eq", "ne", "lt", "le", "gt", "ge"]


def _fixed(name: str, cls: type, doc: str) -> NodeSpec:
    return NodeSpec(name, "leaf", NoParams, lambda node_name, p, ctx: cls(name=node_name), doc, category="basic")


class TickCounterParams(NodeParams):
    ticks: NonNegativeInt
    then: Literal["success", "failure"] = "success"


class SetBlackboardParams(NodeParams):
    key: str
    value: Any = None
    overwrite: bool = True


class CheckBlackboardParams(NodeParams):
    key: str
    value: Any = None
    op: Op = "eq"


class WaitForBlackboardParams(NodeParams):
    key: str


def _tick_counter(name: str, p: TickCounterParams, ctx: Context) -> py_trees.behaviour.Behaviour:
    return py_trees.behaviours.TickCounter(name=name, duration=p.ticks, completion_status=STATUSES[p.then])


def _set_bb(name: str, p: SetBlackboardParams, ctx: Context) -> py_trees.behaviour.Behaviour:
    return py_trees.behaviours.SetBlackboardVariable(name=name, variable_name=p.key, variable_value=p.value,
                                                     overwrite=p.overwrite)


def _check_bb(name: str, p: CheckBlackboardParams, ctx: Context) -> py_trees.behaviour.Behaviour:
    return py_trees.behaviours.CheckBlackboardVariableValue(
        name=name, check=ComparisonExpression(variable=p.key, value=p.value, operator=COMPARISONS[p.op]))


def _wait_bb(name: str, p: WaitForBlackboardParams, ctx: Context) -> py_trees.behaviour.Behaviour:
    return py_trees.behaviours.WaitForBlackboardVariable(name=name, variable_name=p.key)


SPECS: list[NodeSpec] = [
    _fixed("success", py_trees.behaviours.Success, "Returns SUCCESS at once."),
    _fixed("failure", py_trees.behaviours.Failure, "Returns FAILURE at once."),
    _fixed("running", py_trees.behaviours.Running, "Returns RUNNING forever."),
    NodeSpec("tick_counter", "leaf", TickCounterParams, _tick_counter,
             "RUNNING for `ticks` ticks, then `then`.", category="basic"),
    NodeSpec("set_blackboard", "leaf", SetBlackboardParams, _set_bb,
             "Writes `value` to blackboard `key`; SUCCESS.", writes=("<key>",), category="basic"),
    NodeSpec("check_blackboard", "leaf", CheckBlackboardParams, _check_bb,
             "SUCCESS when blackboard `key` compares true (op) with `value`, else FAILURE.",
             reads=("<key>",), category="basic"),
    NodeSpec("wait_for_blackboard", "leaf", WaitForBlackboardParams, _wait_bb,
             "RUNNING until blackboard `key` exists, then SUCCESS.", reads=("<key>",), category="basic"),
]
