name: Disturbance rejection at 5 kN
description: >-
  Force regulation at a 5 kN preload while the test article sweeps 5 mm from
  0.1 to 7 Hz (M.Sc. thesis Akova 2014, chapter 5).
mode: force
preload_n: 5000
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: hold, duration_s: 60, value: 0}
test_article:
  - {type: chirp, duration_s: 60, amplitude: 5, start_hz: 0.1, end_hz: 7, sweep: linear}
