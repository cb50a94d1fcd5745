# Thesis Table 2-2: 1 kN at 10 Hz while the test article moves at 100 mm/s, here
# both ways (a ramp out and back), so both edges of the valve are asked. The thesis's sizing
# assumed the article's speed imposed: use a rigid test article (benches/metu-2014-rigid-article).
name: Requirement 1 kN at 10 Hz, test article at 100 mm/s
description: >-
  Thesis Table 2-2 loading requirement: a 1000 N sine at 10 Hz with the test article moving
  at 100 mm/s out and back; the sizing study profiles/campaigns/thesis-sizing.yaml grades designs by it.
mode: force
reference:
  - {type: hold, duration_s: 0.1, value: 0}
  - {type: sine, duration_s: 2.0, amplitude: 1000, freq_hz: 10}
  - {type: hold, duration_s: 0.2, value: 0}
test_article:
  - {type: hold, duration_s: 0.1, value: -50}
  - {type: ramp, duration_s: 1.0, to: 50}
  - {type: ramp, duration_s: 1.0, to: -50}
  - {type: hold, duration_s: 0.2, value: -50}
