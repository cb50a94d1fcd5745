# Identification experiment 2 of 4, on the free-piston bench (spring pack uncoupled).
name: "Identification: open-loop valve chirp, free piston"
description: >-
  An open-loop valve command swept from 1 to 60 Hz at 1.5 V on the free piston: the spool's
  dynamics and the valve's flow gain (from the spool position to the piston speed), and the
  piston's viscous friction. The low end sets the stroke used: about 5 mm at 1 Hz.
bench: METU load simulator (2014), free piston
informs:
  - valve.bandwidth_hz
  - valve.rated_flow_l_min
  - cylinder.viscous_friction_n_s_per_mm
  - valve.flow_ratio_extension
  - valve.flow_ratio_retraction
  - cylinder.coulomb_friction_n
mode: open_loop
fade_in_s: 0.5
fade_out_s: 0.5
reference:
  - {type: chirp, duration_s: 20, amplitude: 1.5, start_hz: 1, end_hz: 60, sweep: logarithmic}
