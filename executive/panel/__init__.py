"""The operator panel: a web page beside a running cell (``screwdrive run ... --panel [HOST:]PORT``).

It shows the phase, the tree, the holes, the last images and the safety state, and lets an
operator pause and resume the run, abort it, acknowledge a protective stop and decide on a hole
flagged ``operator`` (retry or skip), each journaled with who and when. ``screwdrive panel
[HOST:]PORT`` is its client from a terminal.

- ``bind``: the address and token rules (loopback by default; any other bind needs a token);
- ``control``: the operator's commands, applied between ticks on the runner's thread (pause,
  pacing of virtual time, the acknowledgement channel, the journal);
- ``state``: what the page shows, gathered from the tick observer;
- ``images``: the last images with their overlays;
- ``server``: the HTTP server (aiohttp, on its own thread) and the page in ``static/``;
- ``client``: ``screwdrive panel``.
"""
