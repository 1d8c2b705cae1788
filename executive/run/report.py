"""What a run reports: the per-hole table a person reads and the JSON object a script reads."""

from __future__ import annotations

import py_trees

from screwdrive.behaviours import keys
from screwdrive.executive.run.runner import RunResult
from screwdrive.executive.run.session import Session


def _blackboard(key: str, default=None):
    return py_trees.blackboard.Blackboard.storage.get(key, default)


def hole_rows(session: Session) -> list[dict]:
    """One row per hole the cycle screws (the journal's hole plan, in its order; else every hole of
    the part), from the journal (durable) with the twin's truth where known, and each hole's program,
    torque window and attempts."""
    jr = session.journal
    plan = {p["hole_id"]: p for p in jr.hole_plan(jr.cycle_id)} if jr.cycle_id is not None else {}
    rows = []
    for hole_id in plan or session.part.hole_ids:
        attempts = jr.attempts(jr.cycle_id, hole_id)
        last = attempts[-1] if attempts else None
        own = plan.get(hole_id, {})
        rows.append({
            "id": hole_id,
            "program": own.get("program", last.program if last else None),
            "torque_window_nm": [own.get("torque_min_nm"), own.get("torque_max_nm")] if own else None,
            "allowed_attempts": own.get("attempts"),
            "result": jr.hole_status(hole_id) or "pending",
            "attempts": len(attempts),
            "torque_nm": last.torque_nm if last else None,
            "angle_deg": last.angle_deg if last else None,
            "code": last.code if last else "",
            "misalignment_mm": (round(last.misalignment_mm, 4) if last and last.misalignment_mm is not None
                                else None),
        })
    return rows


def safety_rows() -> list[dict]:
    events = _blackboard(keys.SAFETY_EVENTS, []) or []
    return [{"source": e.source, "started_at": round(e.started_at, 3),
             "halted_at": None if e.halted_at is None else round(e.halted_at, 3),
             "ticks_to_halt": None if e.halted_tick is None else e.halted_tick - e.started_tick,
             "cleared_at": None if e.cleared_at is None else round(e.cleared_at, 3)} for e in events]


def summary(session: Session, result: RunResult) -> dict:
    out = {
        "status": result.outcome,
        "variant": session.variant.variant,
        "seed": session.seed,
        "clock": "virtual" if session.clock.is_virtual else "wall",
        "time_s": round(result.time_s, 3),
        "wall_s": round(result.wall_s, 3),
        "ticks": result.ticks,
        "message": result.message,
        "cycle_id": session.journal.cycle_id,
        "resumed": session.resumed,
        "journal": session.journal.path,
        "devices": dict(session.cell.device_types),  # role -> type: which adapter drove each role
        "holes": hole_rows(session),
        "safety_stops": safety_rows(),
    }
    out.update(result.extra)  # e.g. how long the devices' connect phase waited, and its longest gap
    if session.probe is not None:  # the twin counts what a real cell cannot see
        stats = session.probe.stats()
        out["double_screws"] = stats.double_screws
        out["motion_commands_during_stop"] = stats.motion_commands_during_stop
        out["screws_started_during_stop"] = stats.screws_started_during_stop
    return out


def hole_table(rows: list[dict]) -> str:
    head = ("hole", "result", "tries", "torque N·m", "angle °", "code", "misalign mm", "prog", "window N·m")
    lines = ["{:>5} {:<9} {:>5} {:>10} {:>8} {:<14} {:>11} {:>4} {:<11}".format(*head).rstrip()]
    for r in rows:
        torque = f"{r['torque_nm']:.2f}" if r["torque_nm"] is not None else "-"
        angle = f"{r['angle_deg']:.0f}" if r["angle_deg"] is not None else "-"
        mis = f"{r['misalignment_mm']:.3f}" if r["misalignment_mm"] is not None else "-"
        program = "-" if r.get("program") is None else str(r["program"])
        window = r.get("torque_window_nm") or [None, None]
        span = "-" if window == [None, None] else "-".join("…" if w is None else f"{w:g}" for w in window)
        row = (r["id"], r["result"], r["attempts"], torque, angle, r["code"], mis, program, span)
        lines.append("{:>5} {:<9} {:>5} {:>10} {:>8} {:<14} {:>11} {:>4} {:<11}".format(*row).rstrip())
    return "\n".join(lines)
