# Identification experiment 4 of 4: the test article's motion swept under a held force.
name: "Identification: test-article motion sweep"
description: >-
  The test article sweeps 1.5 mm from 0.5 to 12 Hz while the loop holds 1 kN: the article's
  dynamic stiffness (a compliant servo's stiffness, damping and moving mass; an active one's
  gain, feedforward and compliance, not its rate limit, which 113 mm/s does not reach) as the
  force the motion disturbs, and the disturbance path the feedforward must cancel.
bench: METU electro-hydraulic load simulator (2014)
informs:
  - test_article.stiffness_n_per_mm
  - test_article.damping_n_s_per_mm
  - test_article.mass_kg
  - test_article.position_gain_1_s
  - test_article.velocity_feedforward
  - test_article.compliance_mm_per_kn
mode: force
preload_n: 1000
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: hold, duration_s: 30, value: 0}
test_article:
  - {type: chirp, duration_s: 30, amplitude: 1.5, start_hz: 0.5, end_hz: 12, sweep: logarithmic}
