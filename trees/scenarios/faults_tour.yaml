# One of every non-safety fault: a NOK, a hidden hole, a false hole, a slow and a dropped device,
# a tilted placement. For exercising retries and reporting.
name: faults_tour
description: NOK on hole 3, glare over hole 6, a hole-like blob, slow arm, workstation link drop
placement: {roll_deg: 2.0, pitch_deg: -1.5}
noise:
  docking:
    x_mm: {dist: normal, scale: 8.0, source: "scenario: a worse docking than the profile's assumption"}
faults:
  - {kind: nok, hole: "3", attempts: 1, code: TORQUE_LOW}
  - {kind: glare, hole: "6"}
  - {kind: extra_blob, x_mm: 0.0, y_mm: 10.0}
  - {kind: device_slow, device: arm, factor: 1.5}
  - {kind: device_drop, device: workstation, at: {time: 2.0}, clear_after_s: 3.0}
# The glare never clears, so hole 6 is never seen: registration refuses to guess (every image),
# the cycle stops before screwing anything and says why.
expect: {status: failure, holes_ok: [], message: "hole(s) 6 not seen", reached: [Register to CAD],
         not_reached: [Every hole]}
