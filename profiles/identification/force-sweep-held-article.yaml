# Identification experiment 3 of 4: closed-loop force sweep against the held test article.
name: "Identification: force sweep, held test article"
description: >-
  An 800 N force chirp from 0.5 to 30 Hz about a 2 kN preload while the test article holds its
  position: the loop's response from the force reference, which the spring pack's stiffness,
  the valve's flow gain and the supply pressure (through the chamber-pressure levels) shape.
  The hydraulic mode lies above the Nyquist limit of a 1 kHz record: the bulk modulus is only
  weakly identifiable from it.
bench: METU electro-hydraulic load simulator (2014)
informs:
  - spring.stiffness_n_per_mm
  - valve.rated_flow_l_min
  - supply.pressure_mpa
  - fluid.bulk_modulus_mpa
  - cylinder.leakage_mm3_s_per_mpa
mode: force
preload_n: 2000
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: chirp, duration_s: 30, amplitude: 800, start_hz: 0.5, end_hz: 30, sweep: logarithmic}
