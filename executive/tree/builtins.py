"""Composites and py_trees' decorators as declared node types (the tree file's control flow).

Every one builds the real py_trees class; nothing here ticks anything itself.
"""

from __future__ import annotations

from typing import Any, Literal

from py_trees import composites, decorators
from py_trees.common import ComparisonExpression, OneShotPolicy, ParallelPolicy

from screwdrive.behaviours.basic import COMPARISONS, STATUSES
from screwdrive.behaviours.framework.registry import NodeParams, NodeSpec, NoParams


class MemoryParams(NodeParams):
    memory: bool


class ParallelParams(NodeParams):
    policy: Literal["success_on_all", "success_on_one"]
    synchronise: bool = True


class RetryParams(NodeParams):
    attempts: int

    def __post_init__(self) -> None:
        if self.attempts < 1:
            raise ValueError(f"attempts must be >= 1, got {self.attempts}")


class RepeatParams(NodeParams):
    times: int = -1  # -1: forever


class OneShotParams(NodeParams):
    policy: Literal["on_completion", "on_successful_completion"] = "on_successful_completion"


class ConditionParams(NodeParams):
    status: Literal["success", "failure", "running"]


class StatusToBlackboardParams(NodeParams):
    key: str


class GuardParams(NodeParams):
    """The guard is a blackboard comparison, re-checked before every tick of the child."""

    key: str
    value: Any = True
    op: Literal["eq", "ne", "lt", "le", "gt", "ge"] = "eq"


def _parallel(name, children, p: ParallelParams, ctx):
    policy = (ParallelPolicy.SuccessOnAll(synchronise=p.synchronise) if p.policy == "success_on_all"
              else ParallelPolicy.SuccessOnOne())
    return composites.Parallel(name=name, policy=policy, children=children)


def _guard(name, child, p: GuardParams, ctx):
    check = ComparisonExpression(variable=p.key, value=p.value, operator=COMPARISONS[p.op])

    def condition(blackboard) -> bool:  # py_trees passes the guard's client when the arg is named so
        # py_trees 2.6 keeps the value as a generator (there is no ``.value``)
        return check.operator(blackboard.get(check.variable), check.value_generator())

    return decorators.EternalGuard(name=name, child=child, condition=condition, blackboard_keys={p.key})


def _simple(cls: type):
    return lambda name, child, p, ctx: cls(name=name, child=child)


def _decorator(name: str, doc: str, build, params: type = NoParams) -> NodeSpec:
    return NodeSpec(name, "decorator", params, build, doc, category="decorator")


SPECS: list[NodeSpec] = [
    NodeSpec("sequence", "composite", MemoryParams,
             lambda name, children, p, ctx: composites.Sequence(name=name, memory=p.memory, children=children),
             "Ticks children in order; fails on the first failure. memory: resume at the running child.",
             category="composite"),
    NodeSpec("selector", "composite", MemoryParams,
             lambda name, children, p, ctx: composites.Selector(name=name, memory=p.memory, children=children),
             "Ticks children in priority order until one does not fail. memory=false re-checks higher ones.",
             category="composite"),
    NodeSpec("parallel", "composite", ParallelParams, _parallel,
             "Ticks all children every tick; succeeds per policy (success_on_all | success_on_one).",
             category="composite"),
    _decorator("retry", "Re-runs a failing child until it succeeds or fails `attempts` times.",
               lambda name, child, p, ctx: decorators.Retry(name=name, child=child, num_failures=p.attempts),
               RetryParams),
    _decorator("repeat", "Re-runs a succeeding child `times` times (-1: forever); fails when it fails.",
               lambda name, child, p, ctx: decorators.Repeat(name=name, child=child, num_success=p.times),
               RepeatParams),
    _decorator("inverter", "Swaps SUCCESS and FAILURE.", _simple(decorators.Inverter)),
    _decorator("eternal_guard", "Runs the child only while the blackboard condition holds; stops it otherwise.",
               _guard, GuardParams),
    _decorator("one_shot", "Runs the child to completion once, then returns that status without ticking it.",
               lambda name, child, p, ctx: decorators.OneShot(
                   name=name, child=child, policy=OneShotPolicy[p.policy.upper()]), OneShotParams),
    _decorator("condition", "RUNNING until the child returns `status`, then SUCCESS.",
               lambda name, child, p, ctx: decorators.Condition(name=name, child=child, status=STATUSES[p.status]),
               ConditionParams),
    _decorator("status_to_blackboard", "Passes the child's status through and writes it to blackboard `key`.",
               lambda name, child, p, ctx: decorators.StatusToBlackboard(
                   name=name, child=child, variable_name=p.key), StatusToBlackboardParams),
    _decorator("passthrough", "Returns the child's status unchanged.", _simple(decorators.PassThrough)),
    _decorator("failure_is_running", "FAILURE becomes RUNNING.", _simple(decorators.FailureIsRunning)),
    _decorator("failure_is_success", "FAILURE becomes SUCCESS.", _simple(decorators.FailureIsSuccess)),
    _decorator("success_is_failure", "SUCCESS becomes FAILURE.", _simple(decorators.SuccessIsFailure)),
    _decorator("success_is_running", "SUCCESS becomes RUNNING.", _simple(decorators.SuccessIsRunning)),
    _decorator("running_is_failure", "RUNNING becomes FAILURE.", _simple(decorators.RunningIsFailure)),
    _decorator("running_is_success", "RUNNING becomes SUCCESS.", _simple(decorators.RunningIsSuccess)),
]


