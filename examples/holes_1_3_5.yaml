# Assembly Object 1, three of its eight holes: 1, 3 and 5, in that order, hole 3 with its own
# torque window. The part file is the shipped one, unchanged: the arm camera still registers the
# whole eight-hole pattern, and only the holes listed under `holes:` are screwed.
# Includes and the part name shipped files (`subtrees/...`, `parts/...`): nothing to copy.
variant: ao1_holes_1_3_5
description: holes 1, 3, 5 of Assembly Object 1; hole 3 accepted in a narrower torque window
part: parts/assembly_object_1.yaml
cell: cells/sim.yaml
parameters:
  goal: ws1
  marker: ws1
  program: 1               # Kolver program for M4 into this part
  torque_min_nm: 1.9       # every hole's window, unless the hole has its own
  torque_max_nm: 2.5
  screw_attempts: 3
  perceive_attempts: 3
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
                name: Holes 1, 3, 5
                on_failure: continue
                holes: [1, 3, 5]
                overrides:
                  3: {torque_window_nm: [2.0, 2.4], attempts: 2}
                child:
                  include: subtrees/screw_hole.yaml
                  with:
                    program: $program
                    attempts: $screw_attempts
                    torque_min_nm: $torque_min_nm
                    torque_max_nm: $torque_max_nm
            - finish: {name: Park and report}
