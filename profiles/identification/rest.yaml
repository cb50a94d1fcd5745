# Identification experiment 1 of 4: the bench at rest.
name: "Identification: rest"
description: >-
  Ten seconds of zero force with the test article held still: the sensors' offsets and
  noise levels (force, spool, chamber pressures, encoders), which weight every other fit's
  residuals. Run it first on each bench, with the supply on.
informs:
  - sensors.force_noise_std_n
  - sensors.pressure_noise_std_mpa
  - sensors.spool_noise_std_v
mode: force
reference:
  - {type: hold, duration_s: 10, value: 0}
