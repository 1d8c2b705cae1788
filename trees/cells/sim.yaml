# The default cell: the digital twin. (The lead's runner reads `clock` and `tick_hz` from every
# cell file; keep both keys.)
cell: sim
clock: virtual   # virtual: the runner advances simulated time; wall: real cells
tick_hz: 20
