name: Loading 7.5 kN at 1 Hz
description: >-
  7500 N sinusoidal loading at 1 Hz, run against a compliant test article (a
  bench property, not part of the profile). M.Sc. thesis Akova 2014, chapter 5.
mode: force
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: sine, duration_s: 10, amplitude: 7500, freq_hz: 1}
