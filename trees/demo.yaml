# A demo of the tree format on py_trees' own control flow, runnable anywhere: it drives no
# devices. The screwdriving variants are assembly_object_1.yaml and assembly_object_2.yaml.
variant: demo
description: the shape of a screwdriving cycle, with timed stand-ins for every step
parameters:
  travel_s: 3.0
  holes: 3
  screw_s: 1.5
tree:
  sequence:
    name: Demo cycle
    memory: true
    children:
      - parallel:
          name: Arrive and perceive
          policy: success_on_all
          children:
            - wait: {name: Drive to the station, seconds: $travel_s}
            - tick_counter: {name: Look at the part, ticks: 5}
      - repeat:
          name: Every hole
          times: $holes
          child:
            timeout:
              seconds: 10
              child:
                wait: {name: Screw one hole, seconds: $screw_s}
      - set_blackboard: {name: Report, key: /demo/done, value: true}
