name: Loading 6 kN at 1 Hz
description: >-
  6000 N sinusoidal loading at 1 Hz against the compliant test article: near the edge of the
  shipped bench's valve (nominal feasibility margin about +0.4 % of the limit speed), the
  profile of the tolerance campaign profiles/campaigns/thesis-tolerance.yaml.
mode: force
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: sine, duration_s: 10, amplitude: 6000, freq_hz: 1}
