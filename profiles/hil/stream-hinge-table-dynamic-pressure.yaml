name: Streamed dynamic pressure scheduling a hinge table
description: >-
  The hinge-moment curve of hinge-table-manoeuvre.yaml (a negative-slope region of -40 N/mm
  at full pressure between 2 and 5 mm, below the article's own 170 N/mm), scheduled not by
  time but by the dynamic pressure a flight simulator streams over UDP on port 47400, one
  frame per millisecond (the frame: docs/virtual-loads.md). Rows at 3 and 10 kPa; a stream
  silent for 0.2 s unloads the run. Start the sender before the run, e.g. the manoeuvre from
  3 kPa to 10 kPa at 6 s and back by 12 s:
  loadsim stream-send --port 47400 --condition "6.5 - 3.5*cos(pi*t/6)" --duration-s 30
mode: force
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: hold, duration_s: 12, value: 0}
test_article:
  - {type: sine, duration_s: 12, amplitude: 6, freq_hz: 1}
virtual_load:
  model: stream
  port: 47400
  stale_after_s: 0.2
  carries: condition
  position_mm: [-8, -5, -2, 0, 2, 5, 8]
  condition: [3, 10]
  force_n:
    - [-210, -84, -120, 0, 120, 84, 210]
    - [-700, -280, -400, 0, 400, 280, 700]
  rate_n_s_per_mm: 2
  max_force_n: 3000
