name: Virtual spring 300 N/mm, 2.5 mm at 8 Hz
description: >-
  A 300 N/mm virtual spring against a 2.5 mm, 8 Hz sine of the test article:
  the force answers the article's measured motion every tick (hardware-in-the-loop
  loading, issue 12). The fades start and end the motion, and so the load, smoothly.
mode: force
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: hold, duration_s: 10, value: 0}
test_article:
  - {type: sine, duration_s: 10, amplitude: 2.5, freq_hz: 8}
virtual_load:
  model: spring_damper_mass
  stiffness_n_per_mm: 300
  max_force_n: 5000
