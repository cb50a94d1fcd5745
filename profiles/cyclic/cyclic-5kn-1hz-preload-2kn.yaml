name: Cyclic 5 kN at 1 Hz about a 2 kN preload
description: >-
  A 1 Hz cyclic load of 5000 N amplitude about a 2000 N preload (peaks 7 kN, valleys -3 kN),
  20 cycles (duration_s x freq_hz), after a ramp to the preload; the profile of peak-valley
  control (issue 13 item 2, docs/peak-valley-control.md).
mode: force
reference:
  - {type: ramp, duration_s: 1, start: 0, to: 2000}
  - {type: hold, duration_s: 0.5}
  - {type: sine, duration_s: 20, amplitude: 5000, freq_hz: 1, offset: 2000}
  - {type: ramp, duration_s: 1, to: 0}
