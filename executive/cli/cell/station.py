"""``screwdrive station serve --config station.yaml``: the Raspberry Pi side of the workstation.

station.yaml::

    host: 0.0.0.0            # where to listen (the robot's network)
    port: 5700
    token_env: SCREWDRIVE_STATION_TOKEN   # or token: "..." (the same secret as the cell file)
    encoding: jpg            # or png (lossless, larger)
    cameras:                 # OpenCV/V4L2 settings per camera (screwdrive.devices.adapters.cameras.OpenCVConfig)
      c1: {device: /dev/video0, width: 1920, height: 1080, exposure: 156}
      c2: {device: /dev/video2, width: 1920, height: 1080, exposure: 156}
    lights_pin: 17           # GPIO (BCM) of the LED panels' relay; omit for none
    gripper_pin: 27          # GPIO of the gripper's closed sensor; omit: always closed
    emulated: false          # true: serve rendered images of `cell:`'s part instead (rehearsal)
    cell: trees/cells/emulated.yaml
    request_timeout_s: 10    # a whole request must arrive within this (a slow client is cut off)
    idle_timeout_s: 60       # a connection that sends nothing is closed after this
    max_connections: 8       # connection workers; one more gets `busy` and is closed
"""

from __future__ import annotations

import argparse
import logging
import sys

from screwdrive.executive.run.runner import wait_for_signal


def cmd_serve(args: argparse.Namespace) -> int:
    from screwdrive.devices.station.protocol import StationConfigError
    from screwdrive.devices.station.server import StationServiceConfig, make_station_server
    from screwdrive.spec import schema

    # the bounded, located reader every user file goes through (a FIFO or an alias bomb is refused)
    raw = schema.plain(schema.load(args.config)) or {}
    try:
        cfg = StationServiceConfig.from_dict(raw)
    except StationConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    try:
        srv = make_station_server(cfg)
    except Exception as exc:
        print(f"error: cannot start the station server: {exc}", file=sys.stderr)
        return 1
    print(f"station: serving on {srv.host}:{srv.port} (cameras {', '.join(srv.hw.camera_names)})", flush=True)
    srv.start()
    try:
        wait_for_signal()
    finally:
        srv.stop()
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("station", help="workstation (Raspberry Pi) commands",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="station_command", metavar="COMMAND")
    s = sub.add_parser("serve", help="serve the Pi's cameras, lights and gripper to the robot")
    s.add_argument("--config", required=True, metavar="FILE", help="station.yaml")
    s.set_defaults(func=cmd_serve)
    p.set_defaults(func=lambda a: (p.print_help(), 2)[1])
    return p
