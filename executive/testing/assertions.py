"""Assertions for tests of variant trees on the twin, with messages that say what happened.

    from screwdrive.executive.testing.assertions import assert_all_holes_ok, assert_no_motion_during_stop
    result = screwdrive.run("my_variant.yaml", scenario="scenarios/base_stop_docking")
    assert_all_holes_ok(result)
    assert_no_motion_during_stop(result)

Every ``assert_*`` raises ``AssertionError`` naming the holes, times and codes involved, followed
by the run's one-paragraph ``result.explain()``. ``check(result, expectation)`` is the same
without raising: the first failing reason, or None; ``failures`` lists all of them. An
expectation is a scenario's ``expect:`` block (``screwdrive.devices.sim.scenario.Expectation``), a dict of
its fields, a ``Scenario`` (its ``expect``), or None (the default: success, every hole OK).
No double screw and no motion during a stop are checked whatever the expectation says.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from screwdrive.devices.sim.scenario import Expectation, Scenario
from screwdrive.executive.testing.harness import CycleResult

__all__ = [
    "Expectation", "assert_all_holes_ok", "assert_cycle_time_under", "assert_hole_nok", "assert_hole_ok",
    "assert_no_double_screw", "assert_no_motion_during_stop", "assert_not_reached", "assert_reached",
    "assert_resumed_after_clearance", "assert_safety_stops", "assert_status", "assert_truth_agrees",
    "assert_expected", "check", "failures",
]


# -- what went wrong, in words -----------------------------------------------------------------
def _hole_words(h: dict) -> str:
    code = f", {h['code']}" if h.get("code") else ""
    return f"{h['result']} after {h['attempts']} attempt(s){code}"


def _fail(message: str, result: CycleResult) -> None:
    raise AssertionError(f"{message}\n  run: {result.explain()}")


def _hole(result: CycleResult, hole: str) -> dict | None:
    return result.holes.get(str(hole))


def _matches(path: str, node: str) -> bool:
    """A node given as a full path (``Cell/Cycle/Every hole``), a path suffix or just its name."""
    return path == node or path.endswith("/" + node)


# -- the checks (each returns a reason or None) ---------------------------------------------------
def why_status(result: CycleResult, status: str) -> str | None:
    if result.status != status:
        return f"expected status {status}, got {result.status} after {result.time_s:.1f} s: {result.run.message}"
    return None


def why_holes_ok(result: CycleResult, holes: Iterable[str] | None = None) -> str | None:
    wanted = list(result.holes) if holes is None else [str(h) for h in holes]
    unknown = [h for h in wanted if h not in result.holes]
    if unknown:
        return f"no hole(s) {', '.join(unknown)} in the part (holes: {', '.join(result.holes)})"
    bad = [f"hole {h}: {_hole_words(result.holes[h])}" for h in wanted if result.holes[h]["result"] != "ok"]
    if bad:
        return f"{len(bad)} of {len(wanted)} hole(s) not OK: " + "; ".join(bad)
    return None


def why_hole(result: CycleResult, hole: str, want: str, attempts: int | None = None,
             code: str | None = None) -> str | None:
    h = _hole(result, hole)
    if h is None:
        return f"no hole {hole} in the part (holes: {', '.join(result.holes)})"
    parts = [want] + ([f"after {attempts} attempt(s)"] if attempts is not None else []) + (
        [f"with code {code}"] if code else [])
    if h["result"] != want or (attempts is not None and h["attempts"] != attempts) or (code and h["code"] != code):
        return f"hole {hole}: expected {' '.join(parts)}, got {_hole_words(h)}"
    return None


def why_attempts(result: CycleResult, hole: str, attempts: int) -> str | None:
    h = _hole(result, hole)
    if h is None:
        return f"no hole {hole} in the part (holes: {', '.join(result.holes)})"
    if h["attempts"] != attempts:
        return f"hole {hole}: expected {attempts} attempt(s), got {_hole_words(h)}"
    return None


def why_motion_during_stop(result: CycleResult, max_ticks_to_halt: int = 1) -> str | None:
    s = result.summary
    moves, screws = s.get("motion_commands_during_stop", 0), s.get("screws_started_during_stop", 0)
    problems = []
    if moves or screws:
        when = ""
        if result.probe is not None:
            ts = [f"{e.t:.2f} s ({e.device} {e.message})" for e in result.probe.events()
                  if e.kind in ("motion_during_stop", "screw_during_stop")][:3]
            when = f" (first: {', '.join(ts)})" if ts else ""
        problems.append(f"{moves} motion command(s) and {screws} tightening(s) started during a safety stop{when}")
    for st in result.safety_stops:
        if st["halted_at"] is None:
            problems.append(f"{st['source']} stop at {st['started_at']} s was never halted")
        elif st["ticks_to_halt"] is not None and st["ticks_to_halt"] > max_ticks_to_halt:
            problems.append(f"{st['source']} stop at {st['started_at']} s halted after {st['ticks_to_halt']} ticks "
                            f"(at {st['halted_at']} s; allowed {max_ticks_to_halt})")
    return "; ".join(problems) or None


def why_not_resumed(result: CycleResult, stops: int | None = None) -> str | None:
    ss = result.safety_stops
    if stops is not None and len(ss) != stops:
        return f"expected {stops} safety stop(s), the tree saw {len(ss)}"
    if not ss:
        return "no safety stop happened, so nothing resumed" if stops is None else None
    for st in ss:
        if st["cleared_at"] is None:
            return (f"{st['source']} stop at {st['started_at']} s was never cleared "
                    f"(the run ended {result.status} at {result.time_s:.1f} s)")
    last = max(st["cleared_at"] for st in ss)
    if result.status != "success":
        return (f"the cycle did not finish after the last clearance at {last} s: "
                f"{result.status} at {result.time_s:.1f} s: {result.run.message}")
    return None


def why_double_screw(result: CycleResult) -> str | None:
    n = result.summary.get("double_screws", 0)
    if n:
        holes = ([e.data.get("hole") for e in result.probe.events() if e.kind == "double_screw"]
                 if result.probe is not None else [])
        return f"{n} double screw(s)" + (f" into hole(s) {', '.join(map(str, holes))}" if holes else "")
    return None


def why_truth(result: CycleResult) -> str | None:
    """The twin's truth agrees with the report: the holes reported OK are the ones that got a screw,
    each within its allowance."""
    probe = result.probe
    if probe is None:
        return None
    ok = {h for h, v in result.holes.items() if v["result"] == "ok"}
    pre = set(probe.prescrewed_holes())
    screwed = set(probe.screwed_holes()) - pre
    if result.summary.get("resumed"):
        screwed = screwed | (ok - screwed)  # a resumed cycle's earlier screws were in another world
    if ok != screwed:
        return (f"the report and the twin disagree: reported OK {sorted(ok)}, really screwed {sorted(screwed)}"
                + (f" (pre-screwed {sorted(pre)})" if pre else ""))
    allowance = {h: a for h in result.holes if (a := probe.allowance_mm(h)) is not None}
    off = [f"hole {h}: {v['misalignment_mm']:.3f} mm > {allowance[h]:.3f} mm" for h, v in result.holes.items()
           if v["result"] == "ok" and v["misalignment_mm"] is not None and h in allowance
           and v["misalignment_mm"] > allowance[h]]
    if off:
        return "OK holes outside their allowance: " + "; ".join(off)
    return None


def why_time(result: CycleResult, seconds: float) -> str | None:
    if result.time_s >= seconds:
        return f"cycle took {result.time_s:.1f} s of virtual time ({result.ticks} ticks), bound {seconds:g} s"
    return None


def why_reached(result: CycleResult, node: str, reached: bool = True) -> str | None:
    hits = sorted(p for p in result.reached if _matches(p, node))
    if reached and not hits:
        near = sorted(p for p in result.reached if node.split("/")[-1].lower() in p.lower())[:3]
        return f"node {node!r} never ticked" + (f" (similar that did: {', '.join(near)})" if near else "")
    if not reached and hits:
        return f"node {node!r} ticked, but must never: {', '.join(hits[:3])}"
    return None


# -- the raising forms ---------------------------------------------------------------------------
def _raise(reason: str | None, result: CycleResult) -> None:
    if reason:
        _fail(reason, result)


def assert_status(result: CycleResult, status: str = "success") -> None:
    """The run ended ``status`` (success, failure, time_limit, interrupted)."""
    _raise(why_status(result, status), result)


def assert_all_holes_ok(result: CycleResult, holes: Iterable[str] | None = None) -> None:
    """Every hole of the part (or just ``holes``) is recorded OK."""
    _raise(why_holes_ok(result, holes), result)


def assert_hole_ok(result: CycleResult, hole: str, attempts: int | None = None) -> None:
    """``hole`` is OK (after exactly ``attempts`` tightenings, if given)."""
    _raise(why_hole(result, hole, "ok", attempts), result)


def assert_hole_nok(result: CycleResult, hole: str, attempts: int | None = None, code: str | None = None) -> None:
    """``hole`` is recorded NOK (after exactly ``attempts`` tightenings, with Kolver ``code``, if given)."""
    _raise(why_hole(result, hole, "nok", attempts, code), result)


def assert_no_motion_during_stop(result: CycleResult, max_ticks_to_halt: int = 1) -> None:
    """No motion command and no tightening started while a safety stop lasted, and every stop was
    halted within ``max_ticks_to_halt`` ticks of its start."""
    _raise(why_motion_during_stop(result, max_ticks_to_halt), result)


def assert_resumed_after_clearance(result: CycleResult, stops: int | None = None) -> None:
    """At least one safety stop happened (exactly ``stops``, if given), every one was cleared and
    the cycle went on to succeed."""
    _raise(why_not_resumed(result, stops), result)


def assert_safety_stops(result: CycleResult, n: int) -> None:
    """The tree saw exactly ``n`` safety stops."""
    if len(result.safety_stops) != n:
        stops = ", ".join(f"{s['source']} at {s['started_at']} s" for s in result.safety_stops) or "none"
        _fail(f"expected {n} safety stop(s), got {len(result.safety_stops)}: {stops}", result)


def assert_no_double_screw(result: CycleResult) -> None:
    """No hole got a second screw, and (on the twin) the holes reported OK are exactly the ones
    that really got a screw, each within its allowance."""
    _raise(why_double_screw(result) or why_truth(result), result)


def assert_truth_agrees(result: CycleResult) -> None:
    """The twin's truth agrees with the report (see ``assert_no_double_screw``)."""
    _raise(why_truth(result), result)


def assert_cycle_time_under(result: CycleResult, seconds: float) -> None:
    """The cycle took less than ``seconds`` of virtual (run-clock) time."""
    _raise(why_time(result, seconds), result)


def assert_reached(result: CycleResult, node: str) -> None:
    """A node (its name, a path suffix or its full path like ``Cell/Safety hold/Halt all motion``) ticked."""
    _raise(why_reached(result, node, True), result)


def assert_not_reached(result: CycleResult, node: str) -> None:
    """A node never ticked."""
    _raise(why_reached(result, node, False), result)


# -- expectations --------------------------------------------------------------------------------
def expectation_of(expectation: Any = None, result: CycleResult | None = None) -> Expectation:
    """An ``Expectation`` from one, a dict of its fields, a ``Scenario`` or None (then the result's
    scenario's ``expect:``, else the default)."""
    if isinstance(expectation, Expectation):
        return expectation
    if isinstance(expectation, dict):
        # the fields come from YAML/JSON (untyped): Expectation.__post_init__ and the checks validate them
        fields: dict[str, Any] = {k: ({str(h): n for h, n in v.items()} if k in ("nok", "attempts") else v)
                                  for k, v in expectation.items()}
        return Expectation(**fields)
    if isinstance(expectation, Scenario):
        return expectation.expect or Expectation()
    if expectation is None:
        sc = result.scenario if result is not None else None
        return (sc.expect if sc is not None else None) or Expectation()
    raise TypeError(f"not an expectation: {expectation!r}")


def failures(result: CycleResult, expectation: Any = None) -> list[str]:
    """Every way the run differs from the expectation (empty: it passed)."""
    e = expectation_of(expectation, result)
    # most specific first: the first reason is what `screwdrive test` shows
    out: list[str | None] = []
    for hole, n in e.nok.items():
        out.append(why_hole(result, hole, "nok", n))
    must_ok = [h for h in result.holes if h not in e.nok] if e.holes_ok == "all" else [str(h) for h in e.holes_ok]
    for hole, n in e.attempts.items():  # "hole 3: expected ok after 2 attempt(s), got nok after 1 ..."
        out.append(why_hole(result, hole, "ok", n) if hole in must_ok else why_attempts(result, hole, n))
    out.append(why_holes_ok(result, [h for h in must_ok if h not in e.attempts]))
    if e.max_attempts is not None:
        over = [f"hole {h}: {_hole_words(v)}" for h, v in result.holes.items() if v["attempts"] > e.max_attempts]
        if over:
            out.append(f"expected at most {e.max_attempts} attempt(s) per hole: " + "; ".join(over))
    out.append(why_double_screw(result))
    out.append(why_motion_during_stop(result, e.max_ticks_to_halt))
    out.append(why_truth(result))
    if e.safety_stops is not None and len(result.safety_stops) != e.safety_stops:
        stops = ", ".join(f"{s['source']} at {s['started_at']} s" for s in result.safety_stops) or "none"
        out.append(f"expected {e.safety_stops} safety stop(s), the tree saw {len(result.safety_stops)}: {stops}")
    out.append(why_status(result, e.status))
    resumed = e.resumed if e.resumed is not None else (e.status == "success" and bool(result.safety_stops))
    if resumed:
        out.append(why_not_resumed(result))
    if e.max_time_s is not None:
        out.append(why_time(result, e.max_time_s))
    out += [why_reached(result, n, True) for n in e.reached]
    out += [why_reached(result, n, False) for n in e.not_reached]
    if e.message is not None and e.message not in result.run.message:
        out.append(f"expected the final message to contain {e.message!r}, got {result.run.message!r}")
    seen: list[str] = []
    for reason in out:
        if reason and reason not in seen:
            seen.append(reason)
    return seen


def check(result: CycleResult, expectation: Any = None) -> str | None:
    """The first reason the run does not meet the expectation, or None if it does."""
    found = failures(result, expectation)
    return found[0] if found else None


def assert_expected(result: CycleResult, expectation: Any = None) -> None:
    """The run meets the expectation (default: its scenario's ``expect:``); lists every miss."""
    found = failures(result, expectation)
    if found:
        _fail("not as expected:\n  - " + "\n  - ".join(found), result)
