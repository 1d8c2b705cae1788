"""The blackboard keys of the screwdriving cycle: one place, so writers, readers, the tracer and
the docs agree. Values are plain Python, numpy arrays and dataclasses (never device handles).

Poses are 4x4 numpy arrays in metres (``T_a_b`` maps frame b into frame a).
"""

from __future__ import annotations

PHASE = "/cycle/phase"                    # str: what the cycle is doing now ("navigate", "screw 3/8", ...)
CYCLE_ID = "/cycle/id"                    # int: the journal's cycle row

STATION_FRAMES = "/station/frames"        # dict[str, devices.interfaces.Frame]: 'c1', 'c2' side images
STATION_ESTIMATES = "/station/estimates"  # dict[str, perception StationEstimate]: per camera (box, mask, edge, tilt)
STATION_POSE = "/station/pose"            # behaviours.results.StationPose: roll/pitch (deg), height (mm), label
STATION_CHECK = "/station/check"          # behaviours.results.StationCheck: the station tilt against what the arm saw

ARM_VIEW_POSE = "/arm/view_pose"          # T_B_F: where the flange was sent to take the arm image
ARM_FRAME = "/arm/frame"                  # screwdrive.devices.interfaces.Frame: the arm camera's image
HOLE_DETECTIONS = "/holes/detections"     # perception HoleDetections (circles in pixels)
HOLE_REGISTRATION = "/holes/registration"  # perception Registration (CAD holes in the image, plane pose)
HOLE_TARGETS = "/holes/targets"           # dict[str, T_B_TCP]: where the screwdriver tip must touch each hole
CURRENT_HOLE = "/holes/current"           # str: the hole being screwed
HOLE_RESULTS = "/holes/results"           # dict[str, screwdrive.behaviours.results.HoleResult]
HOLE_PLAN = "/holes/plan"                 # dict[str, perception HoleSettings]: the holes to screw, in order

SAFETY_STOPPED = "/safety/stopped"        # bool: a safety stop is active now
SAFETY_SOURCE = "/safety/source"          # str: 'base_scanner', 'arm_protective_stop', 'arm_emergency_stop', ''
SAFETY_EVENTS = "/safety/events"          # list[screwdrive.behaviours.results.SafetyEvent]

ALL = [v for k, v in dict(globals()).items() if k.isupper() and isinstance(v, str) and v.startswith("/")]
