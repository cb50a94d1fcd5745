name: Rendered impedance sweep, 300 N/mm spring, 12 kg of bench inertia compensated
description: >-
  The 300 N/mm rendered-impedance sweep (test article 2 mm, 0.5 to 15 Hz over 60 s) with the
  law cancelling 12 kg of the bench's residual inertia, which the disturbance feedforward
  (velocity only) leaves in the rendered impedance: the band the spring is rendered within
  1 dB and 10 degrees widens past 8 Hz (docs/virtual-loads.md).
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
  inertia_compensation_kg: 12
  max_force_n: 5000
