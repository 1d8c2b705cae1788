"""Composites and py_trees' decorators as declared node types (the tree file's control flow).

Every one builds the real py_trees class; nothing here ticks anything itself, except ``retry``:
py_trees' Retry with its failure count kept in the cycle's record (:class:`RecordedRetry`), since a
count in memory would grant a fresh budget on every restart.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from py_trees import behaviour, composites, decorators
from py_trees.common import Access, ComparisonExpression, OneShotPolicy, ParallelPolicy, Status

from screwdrive.behaviours import keys
from screwdrive.behaviours.basic import COMPARISONS, STATUSES
from screwdrive.behaviours.framework.context import Context
from screwdrive.behaviours.framework.gated import GatedDecorator
from screwdrive.behaviours.framework.registry import NodeParams, NodeSpec, NoParams
from screwdrive.behaviours.screwing import ForEachHole, current_settings
from screwdrive.spec.schema import Invalid, PositiveInt, Range


class MemoryParams(NodeParams):
    memory: bool


class ParallelParams(NodeParams):
    policy: Literal["success_on_all", "success_on_one"]
    synchronise: bool = True


class RetryParams(NodeParams):
    attempts: PositiveInt

    def __post_init__(self) -> None:
        if self.attempts < 1:
            raise ValueError(f"attempts must be >= 1, got {self.attempts}")


class RepeatParams(NodeParams):
    times: Annotated[int, Range(ge=-1)] = -1  # -1: forever

    def spec_check(self) -> list[Invalid]:
        return [("times", "times must be -1 (forever) or >= 1, got 0")] if self.times == 0 else []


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


class RecordedRetry(GatedDecorator, decorators.Retry):
    """py_trees' Retry whose failures are counted in the cycle's record (``ctx.record``), so a
    stopped and resumed run continues the count instead of starting a fresh budget.

    The count is keyed by the node's path in the tree and, under ``for_each_hole``, the hole being
    worked on (/holes/current): each hole has its own budget, and the same node of the same tree
    file finds its count again after a restart. The outermost retry below a ``for_each_hole`` (the
    hole's retry) takes the hole's own ``attempts`` from /holes/plan where one is given. A budget
    already spent on entry fails at once without ticking the child. A success sets the count back
    to 0: the budget is for failures in a row, as in py_trees. A preemption (a safety stop, a halt)
    is not a failure and counts nothing.
    """

    def __init__(self, name: str, child: behaviour.Behaviour, num_failures: int, ctx: Context):
        super().__init__(name=name, child=child, num_failures=num_failures)
        self.ctx = ctx
        self.bb = self.attach_blackboard_client(name=name)
        self.bb.register_key(keys.CURRENT_HOLE, access=Access.READ)
        self.bb.register_key(keys.HOLE_PLAN, access=Access.READ)
        self.attempts = num_failures  # the tree's; a hole's own replaces it for that hole
        self.key = ""
        self._spent = False

    def counter_key(self) -> str:
        """This node's identity in the record: ``retry:<path>`` plus ``[hole <id>]`` under for_each_hole."""
        names, hole = [], ""
        at: behaviour.Behaviour | None = self
        while at is not None:
            names.append(at.name)
            if isinstance(at, ForEachHole) and self.bb.exists(keys.CURRENT_HOLE):
                hole = str(self.bb.get(keys.CURRENT_HOLE))
            at = at.parent
        return f"retry:{'/'.join(reversed(names))}" + (f"[hole {hole}]" if hole else "")

    def hole_attempts(self) -> int | None:
        """The current hole's own attempts when this is the outermost retry below a for_each_hole."""
        at = self.parent
        while at is not None and not isinstance(at, ForEachHole):
            if isinstance(at, RecordedRetry):
                return None  # an inner retry keeps the tree's count
            at = at.parent
        if at is None or not self.bb.exists(keys.CURRENT_HOLE):
            return None
        return current_settings(self.bb, str(self.bb.get(keys.CURRENT_HOLE))).attempts

    def initialise(self) -> None:
        own = self.hole_attempts()
        self.num_failures = own if own is not None else self.attempts
        self.key = self.counter_key()
        self.failures = self.ctx.record.counter(self.key)
        self._spent = self.failures >= self.num_failures

    def child_may_run(self) -> bool:
        """Not when the budget was spent before this entry (by an earlier run of the same cycle):
        that would be one more try."""
        return not self._spent

    def update(self) -> Status:
        of = f"{self.failures} failure from {self.num_failures}"
        if self._spent:
            self.feedback_message = f"final failure [status: {of}, spent before this run]"
            return Status.FAILURE
        status = self.decorated.status
        if status == Status.FAILURE:
            # Recorded before the next try starts: a crash from here on cannot refund it.
            self.failures = self.ctx.record.increment_counter(self.key)
            of = f"{self.failures} failure from {self.num_failures}"
            if self.failures < self.num_failures:
                self.feedback_message = f"attempt failed [status: {of}]"
                return Status.RUNNING
            self.feedback_message = f"final failure [status: {of}]"
            return Status.FAILURE
        if status == Status.RUNNING:
            self.feedback_message = f"running [status: {of}]"
            return Status.RUNNING
        if self.failures:
            self.ctx.record.reset_counter(self.key)
            self.failures = 0
        self.feedback_message = f"succeeded [status: {of}]"
        return Status.SUCCESS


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
    NodeSpec("retry", "decorator", RetryParams,
             lambda name, child, p, ctx: RecordedRetry(name, child, p.attempts, ctx),
             "Re-runs a failing child until it succeeds or fails `attempts` times; counted in the journal, per hole.",
             reads=(keys.CURRENT_HOLE, keys.HOLE_PLAN), category="decorator"),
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


