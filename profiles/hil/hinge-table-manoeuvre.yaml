name: Hinge-moment table under a manoeuvre
description: >-
  A hinge-moment curve of force against deflection with a negative-slope region
  (-40 N/mm between 2 and 5 mm, well below the article's own 170 N/mm, so the loop
  stays stable), scheduled along a manoeuvre: the dynamic pressure builds from 30 %
  to full over 6 s and falls to 60 % by 12 s. The test article sweeps 6 mm at 1 Hz;
  a rate term of 2 N s/mm damps the load.
mode: force
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: hold, duration_s: 12, value: 0}
test_article:
  - {type: sine, duration_s: 12, amplitude: 6, freq_hz: 1}
virtual_load:
  model: hinge_table
  position_mm: [-8, -5, -2, 0, 2, 5, 8]
  schedule_time_s: [0, 6, 12]
  force_n:
    - [-210, -84, -120, 0, 120, 84, 210]
    - [-700, -280, -400, 0, 400, 280, 700]
    - [-420, -168, -240, 0, 240, 168, 420]
  rate_n_s_per_mm: 2
  max_force_n: 3000
