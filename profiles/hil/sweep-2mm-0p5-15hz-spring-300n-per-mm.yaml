name: Rendered impedance sweep, 300 N/mm spring, test article 2 mm 0.5 to 15 Hz
description: >-
  A 300 N/mm virtual spring while the test article sweeps 2 mm logarithmically from 0.5 to
  15 Hz over 60 s: the force over the article's displacement, divided by the commanded
  stiffness, measures the rendered impedance and its dual-ten band
  (rendered_dual_ten_gain_hz, rendered_dual_ten_phase_hz), to hold against the analysis of
  loadsim analyze --virtual-load.
mode: force
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: hold, duration_s: 60, value: 0}
test_article:
  - {type: chirp, duration_s: 60, amplitude: 2, start_hz: 0.5, end_hz: 15, sweep: logarithmic}
virtual_load:
  model: spring_damper_mass
  stiffness_n_per_mm: 300
  max_force_n: 5000
