# An integrator's variant tree (the worked example of docs/testing-your-trees.md): four holes on
# its own part file, the shipped cycle's shape. `part:` is found beside this file; `include:
# subtrees/...` and `cell: cells/sim.yaml` name shipped files: nothing there, so the installed
# package's own are used, and this file works unchanged outside the checkout (nothing to copy).
variant: my_variant
description: four M4 holes, Kolver program 1, on the twin by default
part: parts/my_part.yaml
cell: cells/sim.yaml
parameters:
  goal: ws1
  marker: ws1
  program: 1
  torque_min_nm: 1.9
  torque_max_nm: 2.5
  screw_attempts: 3        # tightenings per hole before it is recorded NOK
  perceive_attempts: 3     # arm images before the cycle gives up
  on_failure: continue     # a NOK hole: continue with the next hole, or stop the cycle
  arm_ack: operator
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
                            - estimate_station_pose: {name: Estimate tilt and height}
            - align_arm: {name: Align camera to the part}
            - include: subtrees/perceive_holes.yaml
              with: {attempts: $perceive_attempts}
            - for_each_hole:
                name: Every hole
                on_failure: $on_failure
                child:
                  include: subtrees/screw_hole.yaml
                  with:
                    program: $program
                    attempts: $screw_attempts
                    torque_min_nm: $torque_min_nm
                    torque_max_nm: $torque_max_nm
            - finish: {name: Park and report}
