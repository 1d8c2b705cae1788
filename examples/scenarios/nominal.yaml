# A clean cycle: placement and docking drawn from the seed.
name: nominal
description: no faults
expect: {max_attempts: 1, safety_stops: 0, max_time_s: 90, not_reached: [Halt all motion]}
