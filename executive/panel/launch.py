"""``run --panel``: the panel wired to one run — the runner's hold hook, the tick observer, the
cell's operator channels — and its server started; closed again when the run ends."""

from __future__ import annotations

import sys
from typing import TextIO

from screwdrive.executive.panel.bind import Bind, PanelError, panel_token
from screwdrive.executive.panel.control import CHANNEL_NAME, PanelControl
from screwdrive.executive.panel.state import PanelState
from screwdrive.executive.run.runner import Runner
from screwdrive.executive.run.session import Session


class Panel:
    """One run's panel: its control, its state and its server."""

    def __init__(self, session: Session, runner: Runner, bind: Bind, token: str | None, speed: float) -> None:
        try:
            from screwdrive.executive.panel.server import PanelServer
        except ImportError as exc:
            raise PanelError(f"the operator panel needs aiohttp ({exc}): pip install 'screwdrive[panel]'") from None
        self.token, self.generated = panel_token(bind, token)
        hole_ids = list(session.part.hole_ids)
        self.control = PanelControl(clock=session.clock, tree=session.tree, journal=session.journal,
                                    stop=runner.stop, hole_ids=hole_ids, speed=speed)
        self.state = PanelState(variant=session.variant.variant, hole_ids=hole_ids, journal=session.journal,
                                clock=session.clock, ack_channels=session.cell.ack_channels,
                                control_status=self.control.status)
        self.server = PanelServer(bind, self.token, self.state, self.control)
        self.server.start()
        # only once it listens: a panel that failed to start must not be offered as a channel
        runner.hold = self.control.hold
        runner.subscribe(self.state)
        session.cell.operator_channels.append((CHANNEL_NAME, self.control.acknowledged))
        self._finished = False

    def announce(self, stream: TextIO | None = None) -> None:
        out = stream or sys.stderr
        where = (" (listening on every address: from elsewhere, use this computer's name or address)"
                 if self.server.bind.host in ("0.0.0.0", "::", "") else "")
        print(f"panel: {self.server.url}{where}", file=out, flush=True)
        if self.generated:
            print(f"panel: token {self.token} (generated: the panel listens beyond loopback, every request "
                  "must carry it)", file=out, flush=True)

    def finish(self, outcome: str, message: str) -> None:
        self._finished = True
        self.control.close()
        self.state.finish(outcome, message)

    def close(self) -> None:
        """The page reads the final state, then the server stops (idempotent)."""
        if not self._finished:
            self.finish("failed", "the run ended with an internal error")
        self.server.stop()


def open_panel(session: Session, runner: Runner, bind: Bind, token: str | None, speed: float) -> Panel:
    panel = Panel(session, runner, bind, token, speed)
    panel.announce()
    return panel
