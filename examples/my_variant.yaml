# An integrator's variant tree (the worked example of the README's "Testing your variant trees"):
# four holes on its own part file, reusing the shipped subtrees. Outside this checkout, copy
# trees/subtrees/ beside your tree (python -c "import screwdrive.trees as t; print(t.trees_root())" shows
# where the installed package keeps them) and change the include paths.
variant: my_variant
description: four M4 holes, Kolver program 1, on the twin by default
part: parts/my_part.yaml
parameters:
  goal: ws1
  marker: ws1
  program: 1
  torque_min_nm: 1.9
  torque_max_nm: 2.5
  screw_attempts: 3        # tightenings per hole before it is recorded NOK
  arm_ack: operator
tree:
  selector:
    name: Cell
    memory: false
    children:
      - include: ../trees/subtrees/safety_hold.yaml
        with: {arm_ack: $arm_ack}
      - sequence:
          name: Cycle
          memory: true
          children:
            - parallel:
                name: Arrive and perceive
                policy: success_on_all
                children:
                  - sequence:
                      name: Drive and dock
                      memory: true
                      children:
                        - navigate: {name: Navigate to the station, goal: $goal}
                        - dock: {name: Dock at the marker, marker: $marker}
                  - sequence:
                      name: Capture and estimate
                      memory: true
                      children:
                        - capture_station: {name: Capture station images}
                        - estimate_station_pose: {name: Estimate tilt and height}
            - align_arm: {name: Align camera to the part}
            - include: ../trees/subtrees/perceive_holes.yaml
            - for_each_hole:
                name: Every hole
                on_failure: continue
                child:
                  include: ../trees/subtrees/screw_hole.yaml
                  with:
                    program: $program
                    attempts: $screw_attempts
                    torque_min_nm: $torque_min_nm
                    torque_max_nm: $torque_max_nm
            - finish: {name: Park and report}
