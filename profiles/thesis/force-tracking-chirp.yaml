name: Force tracking chirp
description: >-
  1000 N force chirp from 0.1 to 15 Hz with the test article held still
  (M.Sc. thesis Akova 2014, chapter 5).
mode: force
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: chirp, duration_s: 60, amplitude: 1000, start_hz: 0.1, end_hz: 15, sweep: linear}
