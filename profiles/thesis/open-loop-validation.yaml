name: Open-loop validation
description: >-
  3 V sinusoidal valve command at 1 Hz to validate the open-loop model on the
  free-piston bench (M.Sc. thesis Akova 2014, section 3.2).
mode: open_loop
reference:
  - {type: sine, duration_s: 10, amplitude: 3, freq_hz: 1}
