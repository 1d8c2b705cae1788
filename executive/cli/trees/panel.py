"""``screwdrive panel [HOST:]PORT``: attach to the operator panel of a running cell from a terminal."""

from __future__ import annotations

import argparse
import getpass
import json
import os
import textwrap

from screwdrive.executive.cli.exit import Exit
from screwdrive.executive.panel.bind import PanelError, bind_arg

ACTION_FLAGS = (("pause", "pause"), ("resume", "resume"), ("abort", "abort"), ("ack", "acknowledge"))


def panel(args: argparse.Namespace) -> int:
    try:
        from screwdrive.executive.panel import client
    except ImportError as exc:
        raise PanelError(f"screwdrive panel needs aiohttp ({exc}): pip install 'screwdrive[panel]'") from None
    token = args.token if args.token is not None else os.environ.get("SCREWDRIVE_PANEL_TOKEN", "")
    if args.open:
        import webbrowser

        url = args.address.url(token)
        print(url)
        return Exit.OK if webbrowser.open(url) else Exit.FAILED
    actions = [(action, "") for flag, action in ACTION_FLAGS if getattr(args, flag)]
    actions += [("retry", h) for h in args.retry or []] + [("skip", h) for h in args.skip or []]
    if actions:
        who = args.who or _login()
        worst = Exit.OK
        for action, hole in actions:
            reply = client.post(args.address, token, action, who, hole)
            ok = bool(reply.body.get("ok"))
            what = f"{action} {hole}".strip()
            print(("" if ok else "refused: ") + f"{what}: {reply.body.get('message', '')}")
            worst = worst if ok else Exit.FAILED
        return worst
    show = (lambda s: print(json.dumps(s), flush=True)) if args.json else (lambda s: print(client.describe(s),
                                                                                            flush=True))
    if args.follow:
        client.follow(args.address, token, show)
    else:
        show(client.get_state(args.address, token))
    return Exit.OK


def _login() -> str:
    try:
        return getpass.getuser()
    except Exception:  # noqa: BLE001 - no login name (a container): the operator must say
        raise PanelError("say who you are: --who NAME (no login name to take)") from None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("panel", help="attach to a running cell's operator panel (state, pause, acknowledge, ...)",
                       description=textwrap.dedent("""\
                           Attach to the operator panel of a run started with `screwdrive run ... --panel`:
                           print its state (once, or --follow until the run ends), or give the same commands
                           as the page's buttons, journaled with --who and the time. --open opens the page
                           in a browser instead. Exit 1 when the run refuses a command."""),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("address", type=bind_arg, metavar="[HOST:]PORT", help="where the run's panel listens")
    p.add_argument("--token", help="the panel's token (default: $SCREWDRIVE_PANEL_TOKEN; loopback needs none)")
    p.add_argument("--who", help="your name, journaled with each command (default: the login name)")
    p.add_argument("--pause", action="store_true", help="pause: no tick until resumed (nothing new starts)")
    p.add_argument("--resume", action="store_true", help="resume a paused run")
    p.add_argument("--abort", action="store_true", help="halt the run (as Ctrl-C: every running behaviour stops)")
    p.add_argument("--ack", action="store_true", help="acknowledge a safety stop (a protective stop, a reset e-stop)")
    p.add_argument("--retry", action="append", metavar="HOLE", help="screw a hole flagged `operator` again")
    p.add_argument("--skip", action="append", metavar="HOLE", help="leave a hole flagged `operator` (nok)")
    p.add_argument("--follow", action="store_true", help="print the state on every change until the run ends")
    p.add_argument("--json", action="store_true", help="the state as JSON")
    p.add_argument("--open", action="store_true", help="open the page in a web browser")
    p.set_defaults(func=panel)
