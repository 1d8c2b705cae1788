# A deliberately broken variant (for the harness's own tests): assembly_object_1 with the `retry`
# around screwing removed, so one NOK tightening leaves a hole NOK. `screwdrive test` with the
# nok_retry scenario must fail and say so.
variant: no_screw_retry
description: eight M4 holes, Kolver program 1, on the twin by default
part: parts/assembly_object_1.yaml
cell: cells/sim.yaml
parameters:
  method: default          # perception: default (this project's) or paper (the paper's algorithms)
  goal: ws1                # map goal in front of the workstation
  marker: ws1              # the workstation's docking marker
  program: 1               # Kolver program for M4 into this part
  torque_min_nm: 1.9       # accept a tightening only inside this final-torque window
  torque_max_nm: 2.5
  perceive_attempts: 3     # arm images before the cycle gives up
  on_failure: continue     # a NOK hole: continue with the next hole, or stop the cycle
  arm_ack: operator        # arm protective stop: operator acknowledges (or auto)
  drive_timeout_s: 300.0
tree:
  selector:
    name: Cell
    memory: false
    children:
      - include: subtrees/safety_hold.yaml
        with: {arm_ack: $arm_ack}
      - sequence:
          name: Cycle
          memory: true
          children:
            - parallel:
                name: Arrive and perceive
                policy: success_on_all
                children:
                  - timeout:
                      name: Drive in time
                      seconds: $drive_timeout_s
                      child:
                        sequence:
                          name: Drive and dock
                          memory: true
                          children:
                            - navigate: {name: Navigate to the station, goal: $goal}
                            - dock: {name: Dock at the marker, marker: $marker}
                  - retry:
                      name: Station pose
                      attempts: 2
                      child:
                        sequence:
                          name: Capture and estimate
                          memory: true
                          children:
                            - capture_station: {name: Capture station images}
                            - estimate_station_pose: {name: Estimate tilt and height, method: $method}
            - align_arm: {name: Align camera to the part}
            - include: subtrees/perceive_holes.yaml
              with: {attempts: $perceive_attempts, method: $method}
            - for_each_hole:
                name: Every hole
                on_failure: $on_failure
                child:  # BROKEN on purpose: no retry around approach, tighten, retract
                  sequence:
                    name: Approach, tighten, retract
                    memory: true
                    children:
                      - approach_hole: {name: Approach, approach_mm: 30.0, speed: 0.05}
                      - screw: {name: Tighten, program: $program, torque_min_nm: $torque_min_nm,
                                torque_max_nm: $torque_max_nm}
                      - retract: {name: Retract, approach_mm: 30.0, speed: 0.05}
            - finish: {name: Park and report}
