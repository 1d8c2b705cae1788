# A clean cycle: random placement and docking from the seed, no faults.
name: nominal
description: random placement and docking from the seed, no faults
