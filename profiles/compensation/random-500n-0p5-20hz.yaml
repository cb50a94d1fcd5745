# A repeated random load for drive iteration (`loadsim compensate ... --method drive`):
# band-limited noise the loop alone follows to about 116 N rms on the model.
name: Random 500 N rms, 0.5-20 Hz
description: >-
  Band-limited Gaussian load of 500 N rms from 0.5 to 20 Hz about a 1 kN preload, 60 s,
  repeatable (seeded); the feasibility check accepts it with a 31 % margin.
preload_n: 1000
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: random, duration_s: 60, rms: 500, low_hz: 0.5, high_hz: 20, seed: 1}
