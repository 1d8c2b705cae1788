# A clean cycle: random placement and docking from the seed, no faults.
name: nominal
description: random placement and docking from the seed, no faults
# one attempt per hole, no stop, the safety hold never acts, well inside two minutes
expect:
  max_attempts: 1
  safety_stops: 0
  max_time_s: 120
  reached: [Park and report]
  not_reached: [Halt all motion]
